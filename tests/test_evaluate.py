"""The metric's failure breakdown: each failed top-1 grasp gets exactly one reason, and they add up."""

import math

import numpy as np
import pytest
from blocks_dataset import make_blocks_dataset

from lgdkit.evaluate import FAILURES, evaluate, failure_kind, judged
from lgdkit.model.config import make_config
from lgdkit.model.lgd import LGD

GT = np.array([[50.0, 50.0, 24.0, 20.0, 0.0]], dtype=np.float32)


def test_failure_kind_names_the_reason():
    assert failure_kind(GT[0], GT, hit=2, target_id=1) == "wrong_object"
    assert failure_kind(GT[0], GT, hit=-1, target_id=1) == "no_object"
    turned = GT[0].copy()
    turned[4] = math.radians(50)  # overlaps the rectangle (IoU > 0.25) at the wrong angle
    assert failure_kind(turned, GT, hit=1, target_id=1) == "angle"
    shifted = GT[0].copy()
    shifted[0] += 20  # right angle, too little overlap
    assert failure_kind(shifted, GT, hit=1, target_id=1) == "placement"
    assert failure_kind(shifted, GT, hit=None, target_id=1) == "placement"  # no segmentation: geometry only


def test_half_opening_jaws_judge_a_thin_rectangle_as_the_published_figures_do():
    from lgdkit.geometry import grasp_success

    thin = np.array([50.0, 50.0, 24.0, 4.0, 0.0])  # right place and angle, jaws a fifth of the label's: IoU 0.2
    assert not grasp_success(judged(thin, "model"), GT)
    assert judged(thin, "half-opening")[3] == 12.0 and grasp_success(judged(thin, "half-opening"), GT)
    assert thin[3] == 4.0  # the prediction itself is kept


@pytest.fixture(scope="module")
def blocks(tmp_path_factory):
    return make_blocks_dataset(tmp_path_factory.mktemp("blocks") / "data", scenes=4)


def test_breakdown_adds_up_on_an_untrained_model(blocks):
    model = LGD(make_config("tiny"))  # random weights: most top-1 grasps fail, for various reasons
    res = evaluate(model, blocks, samples=4, show_progress=False)
    assert set(res["failures"]) == set(FAILURES)
    assert res["success"] < 1.0
    assert res["success"] + sum(res["failures"].values()) == pytest.approx(1.0, abs=1e-3)
    assert res["any_of_k"] >= res["success"]
    n = res["n_seen"] + res["n_unseen"]
    wrong = (res["wrong_object_seen"] * res["n_seen"] + res["wrong_object_unseen"] * res["n_unseen"]) / n
    assert wrong == pytest.approx(res["wrong_object_rate"])
    assert res["failures"]["wrong_object"] == pytest.approx(res["wrong_object_rate"], abs=1e-3)


def test_jaws_convention_is_recorded_and_checked(blocks, capsys):
    from lgdkit.cli import main
    from lgdkit.errors import InputError

    model = LGD(make_config("tiny"))
    res = evaluate(model, blocks, samples=4, show_progress=False, jaws="half-opening")
    assert res["jaws"] == "half-opening"
    with pytest.raises(InputError, match="Unknown jaw convention 'wide'"):
        evaluate(model, blocks, samples=4, show_progress=False, jaws="wide")
    with pytest.raises(SystemExit) as exc:
        main(["eval", "--data", str(blocks), "--jaws", "wide"])
    assert exc.value.code == 2 and "invalid choice: 'wide'" in capsys.readouterr().err


def test_fractions_are_exact_so_each_figure_is_rounded_once(tmp_path, monkeypatch):
    # k/6 was stored rounded to 4 places and printed to 3: 0.1667 -> "0.167", but 5/33 -> 0.1515 -> "0.151"
    # beside the same figure computed unrounded, "0.152"
    import lgdkit.evaluate as ev

    data = make_blocks_dataset(tmp_path / "data", scenes=3)
    calls = []

    def first_is_angle(*args):
        calls.append(1)
        return "angle" if len(calls) == 1 else "placement"

    monkeypatch.setattr(ev, "failure_kind", first_is_angle)
    res = evaluate(LGD(make_config("tiny")), data, samples=2, show_progress=False)
    n = res["n_seen"] + res["n_unseen"]
    assert n == 6 and calls  # an untrained model: some top-1 grasps fail
    assert res["failures"]["angle"] == 1 / 6
    for k, v in res["failures"].items():
        assert abs(v * n - round(v * n)) < 1e-12, k


def test_out_writes_the_breakdown_and_the_best_worst_grid(blocks, tmp_path, capsys, monkeypatch):
    import cv2

    from lgdkit.cli import main
    from lgdkit.evaluate import score_prepared
    from lgdkit.prepare import prepare

    model = LGD(make_config("tiny"))
    res = evaluate(model, blocks, samples=4, show_progress=False, out=str(tmp_path / "figs"))
    assert res["figures"] == {"failures": str(tmp_path / "figs" / "failures.png"),
                              "samples": str(tmp_path / "figs" / "samples.png")}
    for path in res["figures"].values():
        img = cv2.imread(path)
        assert img is not None and img.std() > 10
    # the per-sample grasps the grid draws are in the original image's pixels: a model answering each sample's
    # first ground-truth grasp (in model-input pixels) is drawn exactly on that grasp of the 80 px image
    import lgdkit.evaluate as ev
    from lgdkit.data.formats import open_dataset

    reader = open_dataset(make_blocks_dataset(tmp_path / "big", scenes=3, size=80))  # letterboxed 80 -> 64 px
    prep = prepare(reader, model, show_progress=False)

    def oracle(model, prep, steps, samples, ddpm, seed, batch_size):
        top = np.concatenate([np.stack([g[0] for g in prep.gt_all]), np.full((len(prep), 1), 0.9)], 1)
        return top.astype(np.float32), np.repeat(top[:, None, :5], samples, 1).astype(np.float32)

    monkeypatch.setattr(ev, "predict_prepared", oracle)
    details: list = []
    score_prepared(model, prep, reader, samples=2, details=details)
    assert len(details) == len(reader) and all(d["success"] and d["failure"] is None for d in details)
    for d in details:
        np.testing.assert_allclose(d["grasp"][:4], reader[d["index"]].grasps[0][:4], atol=1e-3)
    ckpt = tmp_path / "m"
    from lgdkit.model.io import write_model_dir

    write_model_dir(model, ckpt)
    assert main(["eval", "--model", str(ckpt), "--data", blocks, "--samples", "2", "--out", str(tmp_path / "o")]) == 0
    assert "pictures: " in capsys.readouterr().out and (tmp_path / "o" / "samples.png").is_file()
