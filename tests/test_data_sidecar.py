"""prompts.json: language for Cornell and Jacquard folders, and `lgdkit eval` per source."""

import json

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lgdkit.evaluate as evaluate_mod
from lgdkit.cli import main
from lgdkit.data.formats import open_dataset
from lgdkit.data.sidecar import DEFAULT_TEMPLATE, PROMPTS_FILE, PromptSidecar
from lgdkit.errors import DataFormatError
from lgdkit.geometry import grasp_corners

CORNELL_GRASPS = np.array([[320.0, 240.0, 60.0, 20.0, 0.3], [200.0, 300.0, 40.0, 15.0, -1.0]])


def make_cornell(root, ids=("pcd0100", "pcd0101", "pcd0200"), prompts=None):
    """A tiny Cornell folder (plain grey images, two rectangles each); ``prompts`` -> prompts.json."""
    for sid in ids:
        folder = root / sid[3:5]
        folder.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(folder / f"{sid}r.png"), np.full((480, 640, 3), 128, np.uint8))
        lines = [f"{x:.3f} {y:.3f}" for rect in grasp_corners(CORNELL_GRASPS) for x, y in rect]
        (folder / f"{sid}cpos.txt").write_text("\n".join(lines) + "\n")
    if prompts is not None:
        (root / PROMPTS_FILE).write_text(prompts if isinstance(prompts, str) else json.dumps(prompts))
    return root


def make_jacquard(root, names=("1a2b", "3c4d"), views=2, prompts=None):
    for name in names:
        folder = root / "Jacquard_Dataset_0" / name
        folder.mkdir(parents=True, exist_ok=True)
        for v in range(views):
            cv2.imwrite(str(folder / f"{v}_{name}_RGB.png"), np.full((1024, 1024, 3), 100, np.uint8))
            (folder / f"{v}_{name}_grasps.txt").write_text("512.5;400.0;-30.0;80.0;20\n")
    if prompts is not None:
        (root / PROMPTS_FILE).write_text(json.dumps(prompts))
    return root


def test_without_a_sidecar_nothing_changes(tmp_path):
    for reader in (open_dataset(make_cornell(tmp_path / "c")), open_dataset(make_jacquard(tmp_path / "j"))):
        for s in (reader[i] for i in range(len(reader))):
            assert s.prompt == "" and s.target.category == "" and s.target.object_id == -1
            assert s.source is None and s.split == "base"


def test_cornell_ids_patterns_template_and_source(tmp_path):
    prompts = {"template": "pick up the {object}", "source": "cornell-sample",
               "objects": {"pcd0100": "banana",
                           "pcd01*": {"object": "mug", "source": "other", "template": "grasp the {object}"},
                           "pcd0*": "stapler"}}
    ds = open_dataset(make_cornell(tmp_path / "c", prompts=prompts), format="cornell")
    got = {s.id: (s.prompt, s.target.category, s.source) for s in (ds[i] for i in range(len(ds)))}
    assert got == {
        "pcd0100": ("pick up the banana", "banana", "cornell-sample"),  # the exact id beats the patterns
        "pcd0101": ("grasp the mug", "mug", "other"),                   # the first pattern that matches
        "pcd0200": ("pick up the stapler", "stapler", "cornell-sample"),
    }
    np.testing.assert_allclose(ds[0].grasps, CORNELL_GRASPS, atol=2e-3)  # labels are untouched


def test_jacquard_pattern_on_the_shapenet_id_and_default_source(tmp_path):
    prompts = {"objects": {"*_1a2b": "teapot", "*_3c4d": {"object": "toy car"}}}
    ds = open_dataset(make_jacquard(tmp_path / "j", prompts=prompts))
    got = sorted({(s.prompt, s.target.category, s.source) for s in (ds[i] for i in range(len(ds)))})
    assert len(ds) == 4
    assert got == [("grasp the teapot", "teapot", "jacquard"), ("grasp the toy car", "toy car", "jacquard")]
    assert DEFAULT_TEMPLATE == "grasp the {object}"


@pytest.mark.parametrize("doc, message", [
    ("{not json", "not valid JSON"),
    ("[1, 2]", "must hold a JSON object"),
    ({"objects": {"pcd*": "mug"}, "extra": 1}, "unknown key 'extra'"),
    ({"objects": {}}, "'objects' must be a non-empty mapping"),
    ({"objects": ["mug"]}, "'objects' must be a non-empty mapping"),
    ({"template": "grasp it", "objects": {"pcd*": "mug"}}, r"must hold the field \{object\} exactly once"),
    ({"template": "{object} and {object}", "objects": {"pcd*": "mug"}}, "exactly once"),
    ({"template": "grasp the {obj}", "objects": {"pcd*": "mug"}}, "exactly once"),
    ({"template": "grasp the {object", "objects": {"pcd*": "mug"}}, "not a valid template"),
    ({"template": 3, "objects": {"pcd*": "mug"}}, "'template' must be a non-empty string"),
    ({"source": "", "objects": {"pcd*": "mug"}}, "'source' must be a non-empty string"),
    ({"objects": {"pcd*": 7}}, r"objects\['pcd\*'\] must be an object name"),
    ({"objects": {"pcd*": "  "}}, r"objects\['pcd\*'\] must be a non-empty string"),
    ({"objects": {"pcd*": {"name": "mug"}}}, "unknown key 'name'"),
    ({"objects": {"pcd*": {"source": "x"}}}, r"objects\['pcd\*'\].object must be a non-empty string"),
    ({"objects": {"pcd*": {"object": "mug", "template": "hold {thing}"}}}, "exactly once"),
    ({"objects": {"pcd0100": "mug", "pcd0101": "cup"}}, "names no object for sample 'pcd0200'"),
])
def test_bad_sidecars_are_one_sentence_errors(tmp_path, capsys, doc, message):
    root = make_cornell(tmp_path / "c", prompts=doc)
    with pytest.raises(DataFormatError, match=message) as exc:
        open_dataset(root)
    assert PROMPTS_FILE in str(exc.value) and "\n" not in str(exc.value)
    assert main(["data", "stats", str(root)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err and PROMPTS_FILE in err


@settings(max_examples=60, deadline=None)
@given(name=st.text(min_size=1, max_size=30).filter(lambda t: t.strip()),
       before=st.text(alphabet="abc {}", max_size=8).filter(lambda t: "{" not in t and "}" not in t))
def test_any_name_fills_the_template_verbatim(tmp_path_factory, name, before):
    path = tmp_path_factory.mktemp("sc") / PROMPTS_FILE
    path.write_text(json.dumps({"template": before + "{object}!{{x}}", "objects": {"id*": name}}))
    e = PromptSidecar(path, default_source="cornell").entry("id7")
    assert e.object == name.strip()
    assert e.prompt == f"{before}{name.strip()}!{{x}}"  # braces in a name are text, '{{' a literal brace
    assert PromptSidecar(path, default_source="cornell").entry("other") is None


def _fake_predictions(hits: list[bool], any_hits: list[bool]):
    """A ``predict_prepared`` whose top-1 is a ground-truth rectangle where ``hits[i]`` (else far off), and
    one of whose K samples is where ``any_hits[i]``."""

    def predict(model, prep, steps, samples, ddpm=False, seed=0, batch_size=64):
        top = np.zeros((len(prep), 6), np.float32)
        every = np.zeros((len(prep), samples, 5), np.float32)
        for i in range(len(prep)):
            gt = prep.gt_all[i][0]
            miss = gt.copy()
            miss[0] += 5 * gt[2]  # five openings to the side: no overlap
            top[i, :5] = gt if hits[i] else miss
            every[i] = miss
            if any_hits[i]:
                every[i, samples - 1] = gt
        return top, every

    return predict


def test_eval_reports_success_per_source(tmp_path, monkeypatch):
    from lgdkit.model.config import make_config
    from lgdkit.model.lgd import LGD

    ids = ("pcd0100", "pcd0101", "pcd0102", "pcd0200", "pcd0201")
    prompts = {"objects": {"pcd01*": {"object": "mug", "source": "alpha"}, "pcd02*": {"object": "cup",
                                                                                      "source": "beta"}}}
    ds = open_dataset(make_cornell(tmp_path / "c", ids=ids, prompts=prompts))
    order = [ds.sample_id(i) for i in range(len(ds))]
    hits = [sid in ("pcd0100", "pcd0101", "pcd0201") for sid in order]
    any_hits = [h or sid == "pcd0200" for h, sid in zip(hits, order)]
    monkeypatch.setattr(evaluate_mod, "predict_prepared", _fake_predictions(hits, any_hits))
    res = evaluate_mod.evaluate(LGD(make_config("tiny")), str(ds.root), samples=3, show_progress=False)
    assert res["per_source"] == {
        "alpha": {"n": 3, "success": pytest.approx(2 / 3), "any_of_k": pytest.approx(2 / 3)},
        "beta": {"n": 2, "success": pytest.approx(1 / 2), "any_of_k": pytest.approx(1.0)},
    }
    assert res["success"] == pytest.approx(3 / 5) and res["any_of_k"] == pytest.approx(4 / 5)
    # no sidecar: no sources, nothing per source
    plain = evaluate_mod.evaluate(LGD(make_config("tiny")), str(make_cornell(tmp_path / "p")), samples=3,
                                  show_progress=False)
    assert plain["per_source"] == {}


def test_eval_cli_prints_a_line_per_source(tmp_path, monkeypatch, capsys):
    from lgdkit.model.config import make_config
    from lgdkit.model.io import write_model_dir
    from lgdkit.model.lgd import LGD

    write_model_dir(LGD(make_config("tiny")), tmp_path / "model")
    prompts = {"objects": {"pcd01*": {"object": "mug", "source": "alpha"}, "pcd02*": {"object": "cup",
                                                                                      "source": "beta"}}}
    root = make_cornell(tmp_path / "c", prompts=prompts)
    monkeypatch.setattr(evaluate_mod, "predict_prepared", _fake_predictions([True, False, False], [True, True, False]))
    assert main(["--quiet", "eval", "--model", str(tmp_path / "model"), "--data", str(root), "--format", "cornell",
                 "--samples", "2"]) == 0
    out = capsys.readouterr().out
    assert "source alpha: top-1 0.500, some of the K succeeds 1.000 (n=2)" in out
    assert "source beta: top-1 0.000, some of the K succeeds 0.000 (n=1)" in out
    assert main(["--quiet", "eval", "--model", str(tmp_path / "model"), "--data", str(root), "--samples", "2",
                 "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["per_source"]["alpha"] == {"n": 2, "success": 0.5, "any_of_k": 1.0}
