"""`lgdkit eval` of a TorchScript export: one query at a time through the predict() API the robot layer uses,
scored as the batched evaluation scores, with the export's baked settings and one-line refusals."""

import json

import numpy as np
import pytest
import torch
from blocks_dataset import make_blocks_dataset

from lgdkit import load_model
from lgdkit.cli import main
from lgdkit.data.formats import open_dataset
from lgdkit.errors import InputError
from lgdkit.evaluate import evaluate
from lgdkit.export import export_model
from lgdkit.model.config import make_config
from lgdkit.model.io import write_model_dir
from lgdkit.model.lgd import LGD, Prediction

FIGURES = ("seen", "unseen", "H", "success", "any_of_k", "failures", "wrong_object_rate", "heldout_templates",
           "n_seen", "n_unseen", "steps", "samples", "sampler")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny checkpoint, its fp32 export (K = 4, 3 DDIM steps) and a letterboxed blocks dataset (80 -> 64 px)."""
    root = tmp_path_factory.mktemp("evx")
    torch.manual_seed(3)
    ckpt = write_model_dir(LGD(make_config("tiny")), root / "ckpt")
    export_model(str(ckpt), root / "lgd.ts", steps=3, samples=4)
    data = make_blocks_dataset(root / "data", scenes=4, size=80)
    return ckpt, root / "lgd.ts", data


def test_an_export_scores_as_its_eager_model_does_query_by_query(tiny):
    ckpt, ts, data = tiny
    got = evaluate(str(ts), data, show_progress=False)
    want = evaluate(str(ckpt), data, samples=4, steps=3, per_query=True, show_progress=False)
    assert got["per_query"] and want["per_query"] and got["model"] == str(ts)
    assert {k: got[k] for k in FIGURES} == {k: want[k] for k in FIGURES}
    assert got["samples"] == 4 and got["steps"] == 3  # the export's baked settings, not the config's defaults
    # an untrained model: its top-1 grasps fail for several reasons, so the comparison is not vacuous
    assert got["success"] < 1.0 and sum(v > 0 for v in got["failures"].values()) >= 2


class _Oracle:
    """predict() answering each query, in dataset order, with a ground-truth grasp of its sample (original
    pixels), moved by ``shift_px``; its K rows are the sample's first K ground-truth grasps."""

    def __init__(self, reader, shift_px: float = 0.0):
        self.reader, self.shift, self.n = reader, shift_px, 0
        self.cfg = make_config("tiny", samples=3)

    def predict(self, image, prompt, samples=None, steps=None, seed=0, top_k=None, sampler=None):
        s = self.reader[self.n]
        self.n += 1
        assert prompt == s.prompt and image.shape[:2] == (80, 80)  # the picture as read from its file
        g = np.resize(np.asarray(s.grasps, np.float32), (samples, 5)).copy()
        g[:, 0] += self.shift
        return Prediction(np.concatenate([g, np.full((samples, 1), 0.9, np.float32)], 1), np.zeros((80, 80)))


def test_per_query_grasps_are_scored_in_the_original_pictures_pixels(tiny):
    _, _, data = tiny
    reader = open_dataset(data)
    hit = evaluate(_Oracle(reader), data, show_progress=False)
    assert hit["per_query"] and hit["success"] == 1.0 and hit["wrong_object_rate"] == 0.0
    # 20 px right in the 80 px picture (16 px of the model's 64): off the block, onto the background
    miss = evaluate(_Oracle(reader, shift_px=20.0), data, show_progress=False)
    assert miss["success"] == 0.0 and miss["any_of_k"] == 0.0
    assert miss["failures"]["placement"] + miss["failures"]["no_object"] == pytest.approx(1.0)


def test_cli_eval_of_an_export_prints_its_json(tiny, capsys):
    _, ts, data = tiny
    assert main(["eval", "--quiet", "--model", str(ts), "--data", data, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["per_query"] is True and res["samples"] == 4 and res["n_seen"] + res["n_unseen"] == 8


@pytest.mark.parametrize("flags, message", [
    (["--samples", "8"], r"was exported with --samples 4; re-export it with `lgdkit export --samples 8`"),
    (["--steps", "5"], "was exported with --steps 3"),
    (["--sampler", "ddpm"], "was exported with --sampler ddim"),
    (["--empty-prompt"], "does not run query by query"),
    (["--calibrate", "OUT"], "is a TorchScript export: calibrate the checkpoint"),
])
def test_what_an_export_cannot_do_in_eval_is_one_line(tiny, flags, message, capsys, tmp_path):
    _, ts, data = tiny
    flags = [str(tmp_path / "cal") if f == "OUT" else f for f in flags]
    assert main(["eval", "--quiet", "--model", str(ts), "--data", data, *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert __import__("re").search(message, err), err


def test_a_torchscript_file_that_is_no_lgdkit_export_is_one_line_in_eval(tiny, tmp_path, capsys):
    _, _, data = tiny
    path = tmp_path / "other.ts"
    torch.jit.save(torch.jit.script(torch.nn.Linear(2, 2)), str(path))
    assert main(["eval", "--quiet", "--model", str(path), "--data", data]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not an lgdkit export" in err, err


def test_an_exports_predictor_refuses_settings_it_was_not_exported_with(tiny):
    _, ts, _ = tiny
    pred = load_model(str(ts))
    img = np.zeros((40, 50, 3), np.uint8)
    assert pred.predict(img, "grasp the red block", samples=4, steps=3).grasps.shape == (4, 6)
    with pytest.raises(InputError, match="--samples 4"):  # detect --samples 8 used to get K = 4 silently
        pred.predict(img, "grasp the red block", samples=8)


def test_eval_precision_scores_the_exports_arithmetic_and_keeps_the_callers_model(tiny, tmp_path):
    from lgdkit.cache import dataset_cache_dir
    from lgdkit.export import with_precision

    ckpt, _, _ = tiny
    data = make_blocks_dataset(tmp_path / "data", scenes=3)
    model = load_model(ckpt)
    linears = sum(isinstance(m, torch.nn.Linear) for m in model.modules())
    got = evaluate(model, data, samples=4, steps=3, precision="int8", show_progress=False)
    assert got["precision"] == "int8"
    assert sum(isinstance(m, torch.nn.Linear) for m in model.modules()) == linears  # not quantised in place
    # = the batched evaluation of the model whose core is the export's int8 twin; its prompts are encoded by
    # the int8 text layers, in a prompt cache of their own (the fp32 one is not read back)
    fp32 = evaluate(model, data, samples=4, steps=3, show_progress=False)
    twin = load_model(ckpt)
    twin.core = with_precision(twin.core, "int8")
    want = evaluate(twin, data, samples=4, steps=3, show_progress=False)
    assert {k: got[k] for k in FIGURES} == {k: want[k] for k in FIGURES}
    assert fp32["precision"] == "fp32"
    assert len(list(dataset_cache_dir(data).glob("prompts_*.pt"))) == 2
    with pytest.raises(InputError, match="its precision was chosen by `lgdkit export --precision`"):
        evaluate(str(tiny[1]), data, precision="bf16", show_progress=False)
