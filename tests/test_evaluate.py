"""The metric's failure breakdown: each failed top-1 grasp gets exactly one reason, and they add up."""

import math

import numpy as np
import pytest
from blocks_dataset import make_blocks_dataset

from lgdkit.evaluate import FAILURES, evaluate, failure_kind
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
