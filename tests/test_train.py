"""Training: overfit, resume after a kill (same weights as an uninterrupted run), 2-process torchrun."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from blocks_dataset import make_blocks_dataset
from safetensors.torch import load_file

from lgdkit.errors import InputError
from lgdkit.evaluate import evaluate
from lgdkit.train import TrainOptions, train

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}


@pytest.fixture(scope="module")
def blocks(tmp_path_factory):
    return make_blocks_dataset(tmp_path_factory.mktemp("blocks") / "data", scenes=4)


def _opts(data, out, **kw):
    base = dict(data=data, out=str(out), preset="tiny", batch_size=8, lr=2e-3, warmup_steps=20, val_every=10**9,
                ckpt_every=10**9, progress=False, ema_decay=0.99, threads=1)
    base.update(kw)
    return TrainOptions(**base)


@pytest.mark.slow
def test_overfit_tiny_model_reaches_full_success(blocks, tmp_path):
    summary = train(_opts(blocks, tmp_path / "run", max_steps=500, val_data=blocks, val_every=500))
    assert summary["step"] == 500
    res = evaluate(str(tmp_path / "run"), blocks, show_progress=False)
    assert res["seen"] == 1.0 and res["unseen"] == 1.0 and res["wrong_object_rate"] == 0.0
    lines = [json.loads(x) for x in (tmp_path / "run/metrics.jsonl").read_text().splitlines()]
    logs = [x for x in lines if "l_diffusion" in x]
    # the diffusion loss falls (the hinged contrastive term is noisy by design: ||eps||^2 - M)
    assert any("val" in x for x in lines) and logs[0]["l_diffusion"] > 2 * logs[-1]["l_diffusion"]


def test_refuses_to_overwrite_a_run_without_resume(blocks, tmp_path):
    train(_opts(blocks, tmp_path / "run", max_steps=2))
    with pytest.raises(InputError):
        train(_opts(blocks, tmp_path / "run", max_steps=2))


def test_val_max_caps_the_validation_set_and_zero_means_all(blocks, tmp_path):
    from lgdkit.data.formats import open_dataset

    n = len(open_dataset(blocks))
    for cap, expected in ((3, 3), (0, n)):
        train(_opts(blocks, tmp_path / f"run{cap}", max_steps=2, val_data=blocks, val_every=2, val_max=cap))
        lines = [json.loads(x) for x in (tmp_path / f"run{cap}/metrics.jsonl").read_text().splitlines()]
        val = [x["val"] for x in lines if "val" in x][-1]
        assert val["n_seen"] + val["n_unseen"] == expected
    with pytest.raises(InputError, match="val-max"):
        train(_opts(blocks, tmp_path / "bad", max_steps=2, val_data=blocks, val_max=-1))


@pytest.mark.slow
def test_resume_after_kill_matches_uninterrupted_run(blocks, tmp_path):
    steps = 80
    train(_opts(blocks, tmp_path / "ref", max_steps=steps, ckpt_every=5))
    ref = load_file(str(tmp_path / "ref/checkpoint/model.safetensors"))

    run = tmp_path / "killed"
    cmd = [sys.executable, "-m", "lgdkit", "--quiet", "train", "--data", blocks, "--out", str(run), "--preset", "tiny",
           "--batch-size", "8", "--lr", "2e-3", "--max-steps", str(steps), "--ckpt-every", "5", "--threads", "1",
           "--val-every", "1000000000", "--set", "dropout=0"]
    # the CLI uses the same defaults as _opts except warm-up/EMA: pass them through a resume of the same options
    proc = subprocess.Popen(cmd + ["--warmup-steps", "20", "--ema-decay", "0.99"], env=ENV)
    deadline = time.time() + 120
    while time.time() < deadline and not (run / "checkpoint/train_state.pt").exists():
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    state = torch.load(run / "checkpoint/train_state.pt", weights_only=True)
    assert 0 < state["step"] < steps  # killed mid-run
    train(_opts(blocks, run, max_steps=steps, ckpt_every=5, resume=True))
    got = load_file(str(run / "checkpoint/model.safetensors"))
    assert set(got) == set(ref)
    for k in ref:
        torch.testing.assert_close(got[k], ref[k], atol=1e-5, rtol=1e-4)


@pytest.mark.slow
def test_torchrun_two_processes(blocks, tmp_path):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2", "--master_port", "29517", "-m",
           "lgdkit", "--quiet", "train", "--data", blocks, "--out", str(tmp_path / "ddp"), "--preset", "tiny",
           "--batch-size", "4", "--max-steps", "3", "--threads", "1", "--json"]
    out = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads([x for x in out.stdout.splitlines() if x.startswith("{")][0])
    assert summary["world_size"] == 2 and summary["step"] == 3
    assert (tmp_path / "ddp/checkpoint/model.safetensors").exists()


def test_stop_after_then_resume_keeps_the_schedule(blocks, tmp_path):
    train(_opts(blocks, tmp_path / "ref", max_steps=20))
    s = train(_opts(blocks, tmp_path / "boxed", max_steps=20, stop_after=10))
    assert s["step"] == 10
    train(_opts(blocks, tmp_path / "boxed", max_steps=20, resume=True))
    ref = load_file(str(tmp_path / "ref/checkpoint/model.safetensors"))
    got = load_file(str(tmp_path / "boxed/checkpoint/model.safetensors"))
    for k in ref:
        torch.testing.assert_close(got[k], ref[k], atol=1e-5, rtol=1e-4)


def test_scorer_stage_trains_only_the_learned_ranking(blocks, tmp_path):
    train(_opts(blocks, tmp_path / "base", max_steps=30))
    base = load_file(str(tmp_path / "base/checkpoint/model.safetensors"))
    with pytest.raises(InputError):  # the scorer stage needs a model to score
        train(_opts(blocks, tmp_path / "x", max_steps=2, stage="scorer"))
    with pytest.raises(InputError):
        train(_opts(blocks, tmp_path / "y", max_steps=2, init=str(tmp_path / "base"), model_overrides={"nope": 1}))
    with pytest.raises(InputError, match="do not fit"):  # fewer layers than the init model: nothing dropped
        train(_opts(blocks, tmp_path / "z", max_steps=2, init=str(tmp_path / "base"),
                    model_overrides={"fusion_layers": 0}))
    with pytest.raises(InputError, match=r"do not fit.*\(64,\) there, \(32,\) here"):  # other sizes: one clear line
        train(_opts(blocks, tmp_path / "w", max_steps=2, init=str(tmp_path / "base"),
                    model_overrides={"d_model": 32}))
    grown = train(_opts(blocks, tmp_path / "g", max_steps=2, init=str(tmp_path / "base"),
                        model_overrides={"fusion_layers": 2}))
    assert grown["step"] == 2
    summary = train(_opts(blocks, tmp_path / "sc", max_steps=20, init=str(tmp_path / "base"), stage="scorer",
                          val_data=blocks, val_every=20, ckpt_every=10))
    assert summary["step"] == 20 and "last_val" in summary
    with pytest.raises(InputError):  # resuming a scorer run as a full-training run
        train(_opts(blocks, tmp_path / "sc", max_steps=30, resume=True))
    sc = load_file(str(tmp_path / "sc/checkpoint/model.safetensors"))
    assert set(sc) - set(base) and all(k.startswith("core.head.scorer.") for k in set(sc) - set(base))
    for k, v in base.items():  # the model itself is untouched
        assert torch.equal(sc[k], v), k
    cfg = json.loads((tmp_path / "sc/checkpoint/config.json").read_text())["config"]
    assert cfg["score_head"] is True
    logs = [json.loads(x) for x in (tmp_path / "sc/metrics.jsonl").read_text().splitlines()]
    assert {"l_score", "top1_learned", "top1_heuristic", "any_of_k"} <= set(logs[-2])
    res = evaluate(str(tmp_path / "sc"), blocks, show_progress=False)
    assert 0.0 <= res["success"] <= 1.0


def test_grown_layers_start_as_the_identity():
    from lgdkit.model.config import make_config
    from lgdkit.model.grow import grow_layers
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    start = LGD(make_config("tiny", dropout=0.0)).eval()
    grown = LGD(make_config("tiny", dropout=0.0, fusion_layers=3, image_layers=1)).eval()
    weights, added = grow_layers(grown, start)
    assert added == ("core.head.fusion.0.", "core.head.fusion.1.", "core.head.img_layers.0.")
    missing = grown.load_state_dict(weights, strict=False).missing_keys
    assert missing and all(k.startswith(added) for k in missing)
    g = start.cfg.image_size // 16
    patches = torch.randn(2, int(start.core.vision.out_channels), g, g)
    tokens = torch.randn(2, 5, start.core.head.text_proj[0].in_features)
    mask = torch.ones(2, 5, dtype=torch.bool)
    with torch.no_grad():
        a = start.core.head.fuse(patches, tokens, mask)
        b = grown.core.head.fuse(patches, tokens, mask)
    for x, y in zip(a, b):
        assert torch.allclose(x, y, atol=1e-6)
    # and the added layers do train: the zeroed projections get gradients
    loss = grown.core.head.fuse(patches, tokens, mask)[1].pow(2).sum()
    loss.backward()
    assert grown.core.head.fusion[0].cross_attn.out_proj.weight.grad.abs().sum() > 0


def test_added_feature_channels_start_at_zero_weight():
    """--init M --set vision_fine=true: the stride-8 channels join the input projection with zero weights,
    so the grown model fuses exactly as M did."""
    from lgdkit.model.config import make_config
    from lgdkit.model.grow import grow_layers
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    kw = dict(vision="efficientnet_lite0", vision_pretrained=False, dropout=0.0)
    start = LGD(make_config("tiny", **kw)).eval()
    grown = LGD(make_config("tiny", vision_fine=True, **kw)).eval()
    weights, added = grow_layers(grown, start)
    assert added == ()
    loaded = grown.load_state_dict(weights, strict=False)
    assert not [k for k in loaded.missing_keys if not k.startswith("core.head.scorer.")]
    images = grown.core.vision.preprocess(torch.randint(0, 256, (2, 3, 64, 64), dtype=torch.uint8))
    tokens = torch.randn(2, 5, start.core.head.text_proj[0].in_features)
    mask = torch.ones(2, 5, dtype=torch.bool)
    with torch.no_grad():
        a = start.core.head.fuse(start.core.vision(images), tokens, mask)
        b = grown.core.head.fuse(grown.core.vision(images), tokens, mask)
    assert grown.core.vision.out_channels == start.core.vision.out_channels + 160
    for x, y in zip(a, b):
        assert torch.allclose(x, y, atol=1e-6)


def test_a_larger_input_keeps_the_learned_positions_resampled():
    """--init M --set image_size=N: M's patch position embeddings are resampled to the new grid (a smooth
    position map stays the same map; its corners stay its corners), and everything else loads as it was."""
    from lgdkit.model.config import make_config
    from lgdkit.model.grow import grow_layers, resample_positions
    from lgdkit.model.lgd import LGD

    torch.manual_seed(0)
    start = LGD(make_config("tiny", dropout=0.0)).eval()
    grown = LGD(make_config("tiny", dropout=0.0, image_size=96)).eval()
    g0, g1 = start.core.head.grid, grown.core.head.grid
    assert (g0, g1) == (4, 6)
    weights, added = grow_layers(grown, start)
    assert added == ()
    assert weights["core.head.img_pos"].shape == grown.core.head.img_pos.shape
    loaded = grown.load_state_dict(weights, strict=False)
    assert not [k for k in loaded.missing_keys if not k.startswith("core.head.scorer.")]
    # a position embedding linear in the cell centres' coordinates resamples to the same linear map
    xy0, xy1 = start.core.head.patch_xy, grown.core.head.patch_xy  # [g*g, 2] cell centres in [-1, 1]
    coef = torch.tensor([[0.3, -0.2, 0.1], [0.05, 0.4, -0.6]])
    lin0 = (xy0 @ coef).unsqueeze(0)
    out = resample_positions(lin0, g1)[0]
    inner = (xy1.abs() <= 1 - 1 / g0).all(1)  # inside the old grid's outer cell centres: exact interpolation
    assert inner.any() and torch.allclose(out[inner], (xy1 @ coef)[inner], atol=1e-5)
    assert torch.equal(resample_positions(lin0, g0), lin0)  # the same grid is the identity
    with pytest.raises(InputError, match="not a square grid"):
        resample_positions(torch.zeros(1, 15, 3), 4)


def test_a_short_run_finishes_its_warm_up_and_a_long_explicit_one_is_warned(blocks, tmp_path, caplog):
    from lgdkit.train import lr_at

    short = TrainOptions(data="unused", max_steps=40, lr=1e-3)  # default warm-up: a tenth of the run
    lrs = [lr_at(s, 40, short) for s in range(40)]
    assert max(lrs) == pytest.approx(1e-3) and lrs[-1] < 0.1 * 1e-3  # peaked, then decayed (was 41/200 of lr)
    long = TrainOptions(data="unused", max_steps=100_000)
    assert [lr_at(s, 100_000, long) for s in (0, 199)] == pytest.approx([5e-4 / 200, 5e-4])  # 200 at most
    with caplog.at_level("WARNING", logger="lgdkit.train"):
        summary = train(_opts(blocks, tmp_path / "run", max_steps=4, warmup_steps=200))
    assert summary["warmup_steps"] == 200
    assert "ends inside the warm-up" in caplog.text and "0.02 of --lr" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="lgdkit.train"):
        assert train(_opts(blocks, tmp_path / "run2", max_steps=4, warmup_steps=None))["warmup_steps"] == 1
    assert "warm-up" not in caplog.text


def test_a_run_plots_its_curves_beside_metrics_jsonl(blocks, tmp_path):
    import cv2

    summary = train(_opts(blocks, tmp_path / "run", max_steps=6, log_every=2, val_data=blocks, val_every=3,
                          val_max=4))
    png = tmp_path / "run" / "curves.png"
    assert summary["curves"] == str(png) and (tmp_path / "run" / "metrics.jsonl").is_file()
    img = cv2.imread(str(png))
    assert img is not None and img.shape[1] > 2 * img.shape[0]  # three panels side by side
    assert img.std() > 10  # something is drawn


def test_training_curves_read_every_record(tmp_path):
    from lgdkit.figures import read_metrics, training_curves

    m = tmp_path / "metrics.jsonl"
    m.write_text('{"step": 1, "lr": 0.1, "loss": 2.0, "l_diffusion": 1.5}\n'
                 '{"step": 1, "val": {"success": 0.2, "seen": 0.3, "unseen": null}}\n'
                 '{"step": 2, "lr": 0.2, "loss": 1.0, "l_diffusion": 0.5}\n{"step": 3, "lr"')  # cut off
    train_recs, val_recs = read_metrics(m)
    assert [r["step"] for r in train_recs] == [1, 2] and val_recs[0]["val"]["unseen"] is None
    assert training_curves(m, tmp_path / "c.png").stat().st_size > 1000


def test_cli_without_out_numbers_its_runs_and_resume_takes_the_latest(blocks, tmp_path, capsys, monkeypatch):
    from lgdkit.cli import main

    monkeypatch.chdir(tmp_path)
    argv = ["train", "--data", blocks, "--preset", "tiny", "--batch-size", "4", "--threads", "1", "--quiet"]
    for name in ("lgd", "lgd2"):
        assert main(argv + ["--max-steps", "1"]) == 0
        assert f"checkpoint: runs/train/{name}/checkpoint" in capsys.readouterr().out
    assert main(argv + ["--max-steps", "2", "--resume"]) == 0
    out = capsys.readouterr().out
    assert "trained 2 steps" in out and "checkpoint: runs/train/lgd2/checkpoint" in out  # the latest, continued
    assert sorted(p.name for p in (tmp_path / "runs" / "train").iterdir()) == ["lgd", "lgd2"]


def test_a_union_of_datasets_trains_on_every_sample_and_keeps_their_scenes_apart(tmp_path):
    from lgdkit.data.formats import open_dataset
    from lgdkit.data.split import Concat, split_val

    a = make_blocks_dataset(tmp_path / "a", scenes=3, seed=1)
    b = make_blocks_dataset(tmp_path / "b", scenes=2, seed=2)
    ra, rb = open_dataset(a), open_dataset(b)
    u = Concat([ra, rb])
    assert len(u) == len(ra) + len(rb)
    # the two datasets' scenes share ids ("s000000", ...): the union's stay apart
    assert ra[0].scene_id == rb[0].scene_id and u[0].scene_id != u[len(ra)].scene_id
    assert len({u[i].scene_id for i in range(len(u))}) == 5 and len({u.sample_id(i) for i in range(len(u))}) == len(u)
    last = u[len(u) - 1]
    assert last.image == rb[len(rb) - 1].image and (u.target_mask(last) == rb.target_mask(rb[len(rb) - 1])).all()
    assert (u.root / u.scenes[last.scene_id]["seg"]).is_file()
    tr, va = split_val(u, fraction=0.4, seed=0)
    assert {u[i].scene_id for i in tr}.isdisjoint({u[i].scene_id for i in va})
    summary = train(_opts([a, b], tmp_path / "run", max_steps=2))
    tr_all, va_all = split_val(u, seed=0)  # training's own split (no --val-data)
    kept = [i for i in tr_all if u[i].template not in set(u.heldout_templates)]
    assert summary["step"] == 2 and summary["samples"] == len(kept) > len(ra)
    with pytest.raises(InputError, match="twice"):
        train(_opts([a, a], tmp_path / "twice", max_steps=2))
    with pytest.raises(InputError, match="does not exist"):
        train(_opts([a, str(tmp_path / "missing")], tmp_path / "missing_run", max_steps=2))
