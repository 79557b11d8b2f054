"""TorchScript export: self-contained, checked against eager, refuses foreign files."""

import json
import os
from typing import Tuple

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lgdkit import load_model
from lgdkit.errors import InputError, ModelFileError
from lgdkit.export import PRECISIONS, export_model, load_exported, sample_image
from lgdkit.model.config import make_config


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
    assert rep["precision"] == precision and rep["max_abs_diff"] <= rep["tolerance"] == PRECISIONS[precision]
    module, meta = load_exported(tmp_path / "lgd.ts")
    assert meta["export"]["precision"] == precision
    graph = str(module.infer_tokens.graph)
    consts = module.infer_tokens.code_with_constants[1].values()
    if precision == "int8":
        assert "quantized::linear_dynamic" in graph
    else:
        assert any(isinstance(c, torch.Tensor) and c.dtype == torch.bfloat16 for c in consts)
    assert rep["max_abs_diff_vs_fp32"] > 0  # the precision changed the arithmetic, not only the label
    # the frozen artifact (bf16 constants, int8 packed weights) loads in a fresh process with torch alone (no
    # lgdkit import registers anything) and computes what the export's own check computed
    import subprocess
    import sys

    code = ("import sys, torch; m = torch.jit.load(sys.argv[1]); torch.set_num_threads(1); "
            "img = (torch.arange(50 * 70 * 3) % 251).to(torch.uint8).reshape(50, 70, 3); "
            "print(m(img, 'grasp the green mug', 2).tolist())")
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "lgd.ts")], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    img = (torch.arange(50 * 70 * 3) % 251).to(torch.uint8).reshape(50, 70, 3)
    with torch.no_grad():
        want = module(img, "grasp the green mug", 2)
    np.testing.assert_allclose(np.array(json.loads(done.stdout)), want.numpy(), atol=1e-4)


def test_each_precision_folds_the_batch_norms_and_bf16_runs_the_convolutions_in_bf16(tiny_ckpt):
    """The export's eager twin (``with_precision``): batch norms folded into the convolutions at every precision,
    the convolutions in bf16 for bf16 only (features still float32 for the rest of the model, and cached apart
    by ``lgdkit.prepare``), the sampler's input layers fused in fp32 only; the model itself is not changed."""
    from types import SimpleNamespace

    from torch import nn

    from lgdkit.export import with_precision
    from lgdkit.prepare import _encoder_settings

    model = load_model(tiny_ckpt)
    x = model.core.vision.preprocess(torch.randint(0, 256, (1, 3, 64, 64), dtype=torch.uint8))
    with torch.no_grad():
        want = model.core.vision(x)
        for precision, conv_dtype in (("fp32", torch.float32), ("bf16", torch.bfloat16), ("int8", torch.float32)):
            core = with_precision(model.core, precision)
            convs = [m for m in core.vision.modules() if isinstance(m, nn.Conv2d)]
            assert convs and all(c.weight.dtype == conv_dtype for c in convs)
            assert not any(isinstance(m, nn.BatchNorm2d) for m in core.vision.modules())
            assert core.head.denoiser.fused == (precision == "fp32")
            got = core.vision(x)
            assert got.dtype == torch.float32
            assert torch.allclose(got, want, atol=(1e-4 if conv_dtype == torch.float32 else 0.1) * want.abs().max())
    assert any(isinstance(m, nn.BatchNorm2d) for m in model.core.vision.modules()) and not model.core.vision.bf16
    for precision in ("bf16", "int8"):  # int8 computes the fp32 features: it shares their cache, bf16 does not
        twin = SimpleNamespace(cfg=model.cfg, core=with_precision(model.core, precision))
        assert (_encoder_settings(twin) != _encoder_settings(model)) == (precision == "bf16")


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


def test_small_exports_are_padded_past_torchscripts_eager_error_reports_and_otherwise_unchanged(tiny_ckpt,
                                                                                                   tmp_path):
    from lgdkit.export import EAGER_REPORT_BYTES, pad_code_for_fast_load, script_exported, with_precision

    model = load_model(tiny_ckpt)
    scripted = script_exported(with_precision(model.core, "fp32"), 2, 3, False)
    plain = tmp_path / "plain.ts"
    torch.jit.save(scripted, str(plain))
    before = torch._C.PyTorchFileReader(str(plain))
    records = {n: before.get_record(n) for n in before.get_all_records()}
    code = "code/" + "/".join(scripted._c._type().qualified_name().split(".")[:-1]) + ".py"
    assert len(records[code]) < EAGER_REPORT_BYTES  # the tiny preset's code is small: the case padded
    assert pad_code_for_fast_load(plain, scripted)
    after = torch._C.PyTorchFileReader(str(plain))
    padded = {n: after.get_record(n) for n in after.get_all_records()}
    assert set(padded) == set(records) and len(padded[code]) >= EAGER_REPORT_BYTES
    assert padded[code].startswith(records[code]) and set(padded[code][len(records[code]):].split(b"\n")[-2]) == {35}
    assert all(padded[n] == records[n] for n in records if n not in (code, ".data/serialization_id"))
    assert not pad_code_for_fast_load(plain, scripted)  # large enough now: left alone
    assert not list(tmp_path.glob("*.tmp"))
    img = torch.from_numpy(sample_image(64))
    with torch.no_grad():
        assert torch.equal(torch.jit.load(str(plain))(img, "grasp the mug", 3), scripted(img, "grasp the mug", 3))
    # and export_model writes the padded artifact
    export_model(str(tiny_ckpt), tmp_path / "lgd.ts", steps=2, samples=3)
    out = torch._C.PyTorchFileReader(str(tmp_path / "lgd.ts"))  # (scripted again: another mangled name)
    assert max(out.get_record_size(n) for n in out.get_all_records() if n.endswith(".py")) >= EAGER_REPORT_BYTES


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
                      sweep_samples=(3,), sweep_threads=(2,), runner=None)
    for k in ("eager_p50_ms", "eager_uncached_p50_ms", "torchscript_p50_ms", "ddim_steps", "ddim_p50_ms",
              "ddpm1000_p50_ms", "artifact_mb", "stream_fps"):
        assert r[k] > 0, k
    assert r["ddpm1000_p50_ms"] > r["ddim_p50_ms"] and r["export_max_abs_diff"] <= 1e-2
    # every stage's FLOPs and achieved rate, against a peak probed in the same run
    assert r["peak_gflops_per_s"]["fp32"] > 0
    for stage in ("vision_encoder", "fusion", "sampling", "text_encoder"):
        assert r["stage_gflop"][stage] > 0 and r["stage_gflops_per_s"][stage] > 0, stage
        # the same stages as the fp32 export computes them (sampling net of its fusion, which can round to 0)
        assert r["torchscript_split_p50_ms"][stage] >= 0 and r["torchscript_stage_gflops_per_s"][stage] >= 0
        assert stage == "sampling" or r["torchscript_split_p50_ms"][stage] > 0, stage
    # fp32 at K = 2 and 3, bf16 and int8 at K = 2; each at 1 and 2 threads, prompt per call and cached
    cells = {(v["precision"], v["samples"], v["threads"], v["prompt"]) for v in r["torchscript_variants"]}
    assert cells == {(p, k, t, how) for p, k in [("fp32", 2), ("fp32", 3), ("bf16", 2), ("int8", 2)]
                     for t in (1, 2) for how in ("prompt each call", "cached prompt")}
    assert r["best_threads"] in (1, 2) and {e["precision"] for e in r["exports"]} == {"fp32", "bf16", "int8"}
    assert r["cpp_runner"] is None and "not asked" in r["cpp_runner_note"]  # timed in tests/test_export_cpp.py


def test_the_export_stage_split_times_the_fp32_exports_arithmetic(tiny_ckpt):
    """``lgdkit bench latency``'s TorchScript split scripts and freezes the stages of the fp32 export's eager
    twin: each stage gives that twin's numbers (so the times are of what the artifact computes)."""
    import torch

    from lgdkit import load_model
    from lgdkit.bench import STAGES, _ExportStages
    from lgdkit.export import sample_image, with_precision

    m = load_model(str(tiny_ckpt))
    twin = with_precision(m.core, "fp32")
    stages = torch.jit.freeze(torch.jit.script(_ExportStages(twin, 2, 3).eval()), preserved_attrs=list(STAGES))
    lb, *_ = twin.letterbox(torch.from_numpy(sample_image(m.cfg.image_size)))
    with torch.no_grad():
        tokens, mask = twin.encode_prompt("grasp the red mug")
        patches = twin.encode_image(lb)
        st_tokens, st_mask = stages.text("grasp the red mug")
        assert torch.allclose(st_tokens, tokens, atol=1e-5) and torch.equal(st_mask, mask)
        assert torch.allclose(stages.vision(lb), patches, atol=1e-4)
        assert torch.allclose(stages.fusion(patches, tokens, mask), twin.head.fuse(patches, tokens, mask)[0],
                              atol=1e-5)
        assert torch.allclose(stages.sampling(patches, tokens, mask),
                              twin.sample(patches, tokens, mask, 0, 2, 3, False)[1], atol=1e-4)


def test_bench_warms_up_past_torchscripts_profiled_and_optimising_calls(capsys):
    """Two untimed calls by default (``WARMUP_CALLS``): the profiling executor's profiled first call and the
    optimising second one; the CLI says the same number."""
    import torch

    from lgdkit.bench import WARMUP_CALLS
    from lgdkit.cli import main

    assert WARMUP_CALLS == torch._C._jit_get_num_profiled_runs() + 1
    with pytest.raises(SystemExit):
        main(["bench", "latency", "--help"])
    assert f"(default {WARMUP_CALLS}," in " ".join(capsys.readouterr().out.split())


@pytest.mark.slow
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
                                sweep_samples=(), sweep_threads=(1,), runner=None)
    finally:
        logging.getLogger("lgdkit.bench").removeHandler(handler)
    assert r["runs"] == 5 and r["ddpm1000_p50_ms"] is None and r["ddim_speedup"] is None
    assert not any("DDPM" in m for m in logs)
    # 6 eager figures, the fp32 export's 4 stages and the export's 2 (prompt per call, cached) of runs + warmup
    # calls, and the stream
    assert len(ticks) == 12 * (5 + bench.WARMUP_CALLS) + 5
    assert any("stream" in m for m in logs) and any("eager" in m for m in logs)


@pytest.mark.slow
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


# ------------------------------------------------------------------------------ arguments first, no leftovers
@pytest.mark.parametrize("kw, message", [
    ({"steps": 0}, "steps must be >= 1"), ({"steps": -5}, "steps must be >= 1"),
    ({"sampler": "euler"}, "sampler must be one of ddim, ddpm"), ({"samples": 10**8}, "samples must be"),
    ({"tolerance_px": float("nan")}, "--tolerance must be"),
])
def test_bad_export_arguments_are_refused_before_the_work(tiny_ckpt, tmp_path, kw, message):
    import time

    t0 = time.perf_counter()
    with pytest.raises(InputError, match=message):
        export_model(str(tiny_ckpt), tmp_path / "lgd.ts", **kw)
    assert time.perf_counter() - t0 < 2 and not list(tmp_path.iterdir())


def test_out_that_is_a_folder_or_under_a_file_is_refused_at_once(tmp_path, capfd):
    import time

    from lgdkit.cli import main

    (tmp_path / "existing").mkdir()
    (tmp_path / "afile").write_text("x")
    t0 = time.perf_counter()
    for out, message in ((tmp_path / "existing", "is a folder"), (tmp_path / "afile" / "lgd.ts", "is a file"),
                         (tmp_path / "lgd.pt", "ending in .ts")):
        assert main(["export", "--model", "no-such-model", "--out", str(out)]) == 2  # refused before the load
        err = capfd.readouterr().err.strip()
        assert message in err and "\n" not in err
    assert time.perf_counter() - t0 < 5


def test_stale_temporary_files_of_killed_exports_are_swept(tmp_path):
    import subprocess
    import sys

    from lgdkit.export import sweep_stale_tmp

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    out = tmp_path / "lgd.ts"
    stale = tmp_path / f".lgd.ts.{dead.pid}.abc123.tmp"
    live = tmp_path / f".lgd.ts.{os.getppid()}.abc123.tmp"  # a running process's: kept
    other = tmp_path / f".model.ts.{dead.pid}.abc.tmp"  # another artifact's: kept
    mine = tmp_path / "notes.tmp"
    for p in (stale, live, other, mine):
        p.write_bytes(b"x" * 1000)
    assert sweep_stale_tmp(out) == [stale]
    assert not stale.exists() and live.exists() and other.exists() and mine.exists()


EXPORT_CHILD = """
import sys
from lgdkit.export import export_model
export_model({ckpt!r}, {out!r}, steps=2, samples=2)
"""


def test_sigterm_during_export_removes_the_temporary_file(tiny_ckpt, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "lgd.ts"
    child = subprocess.Popen([sys.executable, "-c", EXPORT_CHILD.format(ckpt=str(tiny_ckpt), out=str(out))],
                             env={**os.environ, "OMP_NUM_THREADS": "1"}, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not list(tmp_path.glob(".lgd.ts.*.tmp")):
            time.sleep(0.01)
        assert list(tmp_path.glob(".lgd.ts.*.tmp")), "the export never started"
        child.send_signal(signal.SIGTERM)
        child.wait(timeout=60)
    finally:
        child.kill()
    assert not list(tmp_path.glob("*.tmp")) and not out.exists()


# ------------------------------------------------------------------------------ .ts files that misbehave
def _fake_export(tmp_path, name: str, module: torch.nn.Module, samples: int = 4) -> str:
    cfg = make_config("tiny", samples=samples)
    extra = {"config.json": json.dumps(cfg.to_dict()), "lgdkit_version.txt": "test",
             "export.json": json.dumps({"steps": 3, "samples": samples, "sampler": "ddim"})}
    path = str(tmp_path / name)
    torch.jit.save(torch.jit.script(module), path, _extra_files=extra)
    return path


class NaNGrasps(torch.nn.Module):
    def forward(self, image: torch.Tensor, prompt: str, seed: int = 0) -> torch.Tensor:
        return torch.full((4, 6), float("nan"))

    @torch.jit.export
    def infer(self, image: torch.Tensor, prompt: str, seed: int = 0) -> Tuple[torch.Tensor, torch.Tensor]:
        return torch.full((4, 6), float("nan")), torch.zeros(image.shape[0], image.shape[1])


class WrongShape(torch.nn.Module):
    def forward(self, image: torch.Tensor, prompt: str, seed: int = 0) -> torch.Tensor:
        return torch.zeros(4, 5)

    @torch.jit.export
    def infer(self, image: torch.Tensor, prompt: str, seed: int = 0) -> Tuple[torch.Tensor, torch.Tensor]:
        return torch.zeros(4, 5), torch.zeros(image.shape[0], image.shape[1])


class NoInfer(torch.nn.Module):
    def forward(self, image: torch.Tensor, prompt: str, seed: int = 0) -> torch.Tensor:
        return torch.zeros(4, 6)


@pytest.mark.parametrize("module, message", [(NaNGrasps(), "NaN or infinite"),
                                             (WrongShape(), r"grasps of shape \[4, 5\], expected \[4, 6\]"),
                                             (NoInfer(), "has no infer")])
def test_a_ts_with_bad_outputs_or_no_infer_is_one_line(tmp_path, module, message):
    path = _fake_export(tmp_path, "bad.ts", module)
    with pytest.raises(ModelFileError, match=message):
        load_model(path).predict(np.zeros((20, 30, 3), np.uint8), "grasp the mug")


def test_a_ts_with_a_bad_embedded_config_is_refused(tmp_path):
    path = str(tmp_path / "cfg.ts")
    extra = {"config.json": json.dumps({**make_config("tiny").to_dict(), "d_model": "abc"}),
             "lgdkit_version.txt": "test", "export.json": "{}"}
    torch.jit.save(torch.jit.script(NaNGrasps()), path, _extra_files=extra)
    with pytest.raises(ModelFileError, match="'d_model' must be an integer"):
        load_exported(path)


def test_ts_files_are_told_apart_by_lgdkit_load_model_only(tmp_path):
    """``lgdkit.load_model`` dispatches ``.ts`` exports; the checkpoint loader neither does nor imports the
    export module (no model.io <-> export import circle)."""
    import subprocess
    import sys

    from lgdkit.export import ExportedPredictor
    from lgdkit.model import io

    code = "import sys, lgdkit.model.io; print('lgdkit.export' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout == "False\n"
    path = _fake_export(tmp_path, "ok.ts", NoInfer())
    with pytest.raises(ModelFileError, match="is a file.*TorchScript export"):
        io.load_model(path)
    with pytest.raises(ModelFileError, match="has no infer"):  # reached the export loader
        load_model(path)
    assert isinstance(load_model(_fake_export(tmp_path, "loads.ts", NaNGrasps())), ExportedPredictor)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 12), st.integers(0, 2**31 - 1), st.floats(0.0, 0.3))
def test_grasp_set_distance_ignores_the_order_of_the_rows(k, seed, jitter):
    """Rows whose scores tie may come out in either order: the self-check pairs them instead of reading them
    in order, so a permuted, slightly moved copy is as far as the move (θ modulo π), not as two grasps."""
    from lgdkit.export import grasp_set_distance

    rng = np.random.default_rng(seed)
    a = np.concatenate([rng.uniform(0, 200, (k, 4)), rng.uniform(-np.pi / 2, np.pi / 2, (k, 1)),
                        rng.uniform(0, 1, (k, 1))], 1)
    moved = a + rng.uniform(-jitter, jitter, a.shape)
    moved[:, 4] = np.remainder(moved[:, 4] + np.pi / 2, np.pi) - np.pi / 2  # a θ near ±π/2 may wrap
    b = moved[rng.permutation(k)]
    assert grasp_set_distance(a, b) <= jitter + 1e-9
    assert grasp_set_distance(a, a[::-1]) == 0.0
    far = b.copy()
    far[0, 0] += 50.0  # one grasp really elsewhere: whatever it is paired with, that pair's distance counts
    nearest = np.abs(far[0, [0, 1, 2, 3, 5]] - a[:, [0, 1, 2, 3, 5]]).max(1).min()
    assert grasp_set_distance(a, far) >= nearest - 1e-9
    if k == 1:
        assert grasp_set_distance(a, far) == pytest.approx(50.0, abs=jitter + 1e-9)


def test_grasp_set_distance_reads_a_swap_of_tied_scores_as_no_difference():
    from lgdkit.export import grasp_set_distance

    a = np.array([[10, 10, 20, 8, 0.1, 0.9112], [60, 40, 20, 8, 0.2, 0.9112], [30, 30, 20, 8, 0.3, 0.5]])
    b = a[[1, 0, 2]] + 0.01
    assert np.abs(a - b).max() > 45  # what a row-by-row check read
    assert grasp_set_distance(a, b) == pytest.approx(0.01)
    with pytest.raises(ValueError):
        grasp_set_distance(a, a[:2])
