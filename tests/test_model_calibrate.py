"""Score calibration (lgdkit.model.calibrate): Platt scaling folded into the scorer's last layer."""

import numpy as np
import pytest
import torch

from lgdkit.errors import InputError
from lgdkit.model.calibrate import expected_calibration_error, fit_platt, fold_into_scorer
from lgdkit.model.config import make_config
from lgdkit.model.lgd import LGD


def test_fit_platt_recovers_a_known_link():
    rng = np.random.default_rng(0)
    x = rng.normal(2.0, 2.0, 20000)
    y = (rng.random(x.size) < 1 / (1 + np.exp(-(0.5 * x - 1.0)))).astype(float)
    a, c = fit_platt(x, y)
    assert abs(a - 0.5) < 0.05 and abs(c + 1.0) < 0.08
    # saturated scores (the sigmoid at 1.0 for many samples) still give finite, rank-keeping numbers
    x2 = np.r_[np.full(30, 2.0), np.full(70, 13.8)]
    y2 = np.r_[np.zeros(30), rng.random(70) < 0.6]
    a2, c2 = fit_platt(x2, y2)
    assert np.isfinite([a2, c2]).all() and a2 > 0
    with pytest.raises(InputError, match="at least 10"):
        fit_platt(x[:5], y[:5])


def test_calibration_error_of_a_calibrated_and_an_overconfident_score():
    rng = np.random.default_rng(1)
    p = rng.random(50000)
    ok = rng.random(p.size) < p
    assert expected_calibration_error(p, ok) < 0.01
    assert expected_calibration_error(np.clip(p + 0.3, 0, 1), ok) > 0.2


def test_folding_rescales_the_logits_and_keeps_the_ranking():
    torch.manual_seed(0)
    model = LGD(make_config("tiny", score_head=True)).eval()
    scorer = model.core.head.scorer
    args = (torch.randn(2, 5, 6), torch.randn(2, model.cfg.d_vl), torch.randn(2, model.cfg.d_model, 4, 4),
            torch.rand(2, 5), torch.rand(2, 5))
    with torch.no_grad():
        before = scorer(*args)
        fold_into_scorer(model, 0.5, -1.0)
        after = scorer(*args)
    torch.testing.assert_close(after, 0.5 * before - 1.0, rtol=1e-5, atol=1e-5)
    assert torch.equal(before.argsort(dim=1), after.argsort(dim=1))
    with pytest.raises(InputError, match="reverse the ranking"):
        fold_into_scorer(model, -1.0, 0.0)


def test_calibrate_refuses_a_model_without_a_learned_ranking(tmp_path):
    from lgdkit.model.calibrate import calibrate

    with pytest.raises(InputError, match="no learned ranking"):
        calibrate(LGD(make_config("tiny")), str(tmp_path), str(tmp_path / "out"))
