"""TorchScript export: self-contained, checked against eager, refuses foreign files."""

import numpy as np
import pytest
import torch

from lgdkit.errors import ModelFileError
from lgdkit.export import export_model, load_exported, sample_image
from lgdkit.model.config import make_config
from lgdkit.model.io import load_model, write_model_dir
from lgdkit.model.lgd import LGD


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    torch.manual_seed(0)
    d = tmp_path_factory.mktemp("m") / "ckpt"
    write_model_dir(LGD(make_config("tiny")), d)
    return d


def test_export_reloads_with_torch_alone_and_matches_eager(tiny_ckpt, tmp_path):
    rep = export_model(str(tiny_ckpt), tmp_path / "lgd.ts", steps=3, samples=4)
    assert rep["max_abs_diff"] <= 1e-2 and rep["artifact_mb"] > 0
    # plain torch.jit.load, no lgdkit needed to run it
    files = {"config.json": "", "lgdkit_version.txt": "", "export.json": ""}
    m = torch.jit.load(str(tmp_path / "lgd.ts"), _extra_files=files)
    assert b'"image_size": 64' in files["config.json"] and files["lgdkit_version.txt"]
    img = np.random.default_rng(1).integers(0, 255, (120, 90, 3), dtype=np.uint8)
    out = m(torch.from_numpy(img), "grasp the green mug", 5)
    assert out.shape == (4, 6) and torch.all(out[:-1, 5] >= out[1:, 5])
    eager = load_model(tiny_ckpt).predict(img, "grasp the green mug", samples=4, steps=3, seed=5).grasps
    np.testing.assert_allclose(out.numpy(), eager, atol=1e-3)
    # the predictor wrapper gives the same through the load_model entry point
    pred = load_model(str(tmp_path / "lgd.ts")).predict(img, "grasp the green mug", seed=5)
    np.testing.assert_allclose(pred.grasps, eager, atol=1e-3)
    assert pred.attention.shape == (120, 90)


@pytest.mark.parametrize("precision", ["bf16", "int8"])
def test_reduced_precision_exports_check_against_their_twin_and_differ_from_fp32(precision, tiny_ckpt, tmp_path):
    rep = export_model(str(tiny_ckpt), tmp_path / "lgd.ts", steps=3, samples=4, precision=precision)
    assert rep["precision"] == precision and rep["max_abs_diff"] <= rep["tolerance"] == 1.0
    module, meta = load_exported(tmp_path / "lgd.ts")
    assert meta["export"]["precision"] == precision
    graph = str(module.infer_tokens.graph)
    consts = module.infer_tokens.code_with_constants[1].values()
    if precision == "int8":
        assert "quantized::linear_dynamic" in graph
    else:
        assert any(isinstance(c, torch.Tensor) and c.dtype == torch.bfloat16 for c in consts)
    assert rep["max_abs_diff_vs_fp32"] > 0  # the precision changed the arithmetic, not only the label


def test_export_is_frozen_with_every_entry_point_and_its_predictor_encodes_a_prompt_once(tiny_ckpt, tmp_path):
    export_model(str(tiny_ckpt), tmp_path / "lgd.ts", steps=2, samples=3)
    module, _ = load_exported(tmp_path / "lgd.ts")
    # frozen: the weights are graph constants (MultiheadAttention's in_proj_weight stays an attribute)
    eager = sum(1 for _ in load_model(tiny_ckpt).core.parameters())
    assert len(list(module.named_parameters())) < eager // 4
    img = torch.from_numpy(sample_image(64))
    tokens, mask = module.encode_prompt("grasp the mug")
    g, attn = module.infer_tokens(img, tokens, mask, 4)
    g2, attn2 = module.infer(img, "grasp the mug", 4)
    assert torch.equal(g, g2) and torch.equal(attn, attn2)
    pred = load_model(str(tmp_path / "lgd.ts"))
    calls = []
    real = pred.module
    pred.module = type("Spy", (), {"encode_prompt": lambda self, p: calls.append(p) or real.encode_prompt(p),
                                   "infer_tokens": lambda self, *a: real.infer_tokens(*a)})()
    for _ in range(3):
        np.testing.assert_array_equal(pred.predict(img.numpy(), "grasp the mug", seed=4).grasps, g.numpy())
    assert calls == ["grasp the mug"]


def test_unknown_precision_is_a_user_error(tiny_ckpt, tmp_path):
    from lgdkit.errors import InputError

    with pytest.raises(InputError, match="unknown precision"):
        export_model(str(tiny_ckpt), tmp_path / "lgd.ts", precision="fp16")
    assert not (tmp_path / "lgd.ts").exists()


def test_foreign_and_corrupt_ts_files_are_refused(tmp_path):
    class Other(torch.nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return x

    torch.jit.save(torch.jit.script(Other()), str(tmp_path / "other.ts"))
    with pytest.raises(ModelFileError, match="not an lgdkit export"):
        load_exported(tmp_path / "other.ts")
    (tmp_path / "bad.ts").write_bytes(b"garbage")
    with pytest.raises(ModelFileError, match="not a TorchScript file"):
        load_exported(tmp_path / "bad.ts")


def test_sample_image_is_deterministic():
    assert np.array_equal(sample_image(64), sample_image(64))


@pytest.mark.parametrize("kind", ["corrupt_weights", "bad_config", "newer_version", "foreign_ts", "missing"])
def test_detect_refuses_bad_model_files_with_one_line(kind, tiny_ckpt, tmp_path, capfd):
    import json
    import shutil

    import cv2

    from lgdkit.cli import main

    img = tmp_path / "img.png"
    cv2.imwrite(str(img), np.full((32, 32, 3), 127, np.uint8))
    bad = tmp_path / "model"
    shutil.copytree(tiny_ckpt, bad)
    if kind == "corrupt_weights":
        (bad / "model.safetensors").write_bytes(b"\x00" * 64)
    elif kind == "bad_config":
        (bad / "config.json").write_text("not json")
    elif kind == "newer_version":
        meta = json.loads((bad / "config.json").read_text())
        meta["format_version"] = 99
        (bad / "config.json").write_text(json.dumps(meta))
    elif kind == "foreign_ts":
        class Other(torch.nn.Module):
            def forward(self, x: torch.Tensor) -> torch.Tensor:
                return x

        bad = tmp_path / "other.ts"
        torch.jit.save(torch.jit.script(Other()), str(bad))
    else:
        bad = tmp_path / "nothing_here"
    rc = main(["detect", str(img), "grasp the mug", "--model", str(bad)])
    err = capfd.readouterr().err
    assert rc == 2
    assert err.strip().count("\n") == 0 and "Traceback" not in err and err.startswith("lgdkit detect: error:")


def test_bench_latency_reports_every_figure(tiny_ckpt):
    from lgdkit.bench import bench_latency

    r = bench_latency(str(tiny_ckpt), runs=2, steps=2, samples=2, ddpm=True, ddpm_runs=1, threads=1,
                      sweep_samples=(3,), sweep_threads=(2,))
    for k in ("eager_p50_ms", "eager_uncached_p50_ms", "torchscript_p50_ms", "ddim_steps", "ddim_p50_ms",
              "ddpm1000_p50_ms", "artifact_mb", "stream_fps"):
        assert r[k] > 0, k
    assert r["ddpm1000_p50_ms"] > r["ddim_p50_ms"] and r["export_max_abs_diff"] <= 1e-2
    # every stage's FLOPs and achieved rate, against a peak probed in the same run
    assert r["peak_gflops_per_s"]["fp32"] > 0
    for stage in ("vision_encoder", "fusion", "sampling", "text_encoder"):
        assert r["stage_gflop"][stage] > 0 and r["stage_gflops_per_s"][stage] > 0, stage
    # fp32 at K = 2 and 3, bf16 and int8 at K = 2; each at 1 and 2 threads, prompt per call and cached
    cells = {(v["precision"], v["samples"], v["threads"], v["prompt"]) for v in r["torchscript_variants"]}
    assert cells == {(p, k, t, how) for p, k in [("fp32", 2), ("fp32", 3), ("bf16", 2), ("int8", 2)]
                     for t in (1, 2) for how in ("prompt each call", "cached prompt")}
    assert r["best_threads"] in (1, 2) and {e["precision"] for e in r["exports"]} == {"fp32", "bf16", "int8"}


def test_bench_latency_by_default_skips_ddpm_and_counts_its_calls(tiny_ckpt, monkeypatch):
    """The default run makes runs + warmup calls per figure, none of them a 1000-step DDPM sampling, and
    reports its progress stage by stage."""
    import logging

    from lgdkit import bench

    ticks = []
    monkeypatch.setattr(bench._Progress, "tick", lambda self: ticks.append(1))
    logs = []
    handler = logging.Handler()
    handler.emit = lambda rec: logs.append(rec.getMessage())
    logging.getLogger("lgdkit.bench").addHandler(handler)
    logging.getLogger("lgdkit.bench").setLevel(logging.INFO)
    try:
        r = bench.bench_latency(str(tiny_ckpt), steps=2, samples=2, threads=1, precisions=("fp32",),
                                sweep_samples=(), sweep_threads=(1,))
    finally:
        logging.getLogger("lgdkit.bench").removeHandler(handler)
    assert r["runs"] == 5 and r["ddpm1000_p50_ms"] is None and r["ddim_speedup"] is None
    assert not any("DDPM" in m for m in logs)
    # 6 eager figures and the export's 2 (prompt per call, cached) of runs + warmup calls, and the stream
    assert len(ticks) == 8 * (5 + 1) + 5
    assert any("stream" in m for m in logs) and any("eager" in m for m in logs)


def test_artifact_is_readable_by_others_under_the_umask(tiny_ckpt, tmp_path):
    import os
    import stat

    old = os.umask(0o022)
    try:
        export_model(str(tiny_ckpt), tmp_path / "a.ts", steps=2, samples=2)
        os.umask(0o027)
        export_model(str(tiny_ckpt), tmp_path / "b.ts", steps=2, samples=2)
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.ts").stat().st_mode) == 0o644  # was 0o600 (mkstemp's)
    assert stat.S_IMODE((tmp_path / "b.ts").stat().st_mode) == 0o640


def test_next_step_runs_on_this_machine(tmp_path):
    import shlex
    import sys

    from lgdkit.export import runner_next_step
    from lgdkit.imageio import read_image

    hint = runner_next_step(tmp_path / "lgd.ts")
    words = shlex.split(hint.replace("&&", " "))
    assert "python" not in words and "$(python" not in hint  # no bare interpreter name
    if "cmake" in words:
        assert f"-DPython3_EXECUTABLE={sys.executable}" in words
    picture = tmp_path / "lgd_sample.ppm"
    assert str(picture) in words  # a picture every runner build reads (PPM), written by the hint
    assert picture.read_bytes().startswith(b"P6\n224 224\n255\n")
    np.testing.assert_array_equal(read_image(picture), sample_image(224))
