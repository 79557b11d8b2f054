"""``lgdkit export``: one self-contained TorchScript file for edge robots, checked against the eager model.

The artifact's ``forward(image: Tensor[H, W, 3] uint8, prompt: str, seed: int = 0) -> Tensor[K, 6]`` runs the
whole inference path inside TorchScript: WordPiece tokenizer, MiniLM, vision backbone, fusion, the DDIM (or
DDPM) sampler with its counter-based noise, ranking, letterbox pre-processing and the mapping back to the
original pixels. Rows are (x, y, w, h, θ, score), best first, in the convention of ``lgdkit detect --json``.
``attention(image, prompt, seed)`` returns the prompt's attention map [H, W]; ``encode_prompt(prompt)`` and
``infer_tokens(image, tokens, mask, seed)`` split a query so that a stream encodes its prompt once.
``config.json``, ``export.json`` (steps, samples, sampler, precision) and ``lgdkit_version.txt`` travel in
``_extra_files``.

Speed: the vision backbone's batch norms are folded into its convolutions before scripting (the eager twin
the self-check compares with computes with the same weights), the scripted module is frozen (weights become
constants), the vision backbone runs channels-last, in fp32 the denoiser's per-step input layers are fused
(``Denoiser.fuse_for_inference``), and ``precision`` can put the Linear layers (text encoder, fusion FFNs,
denoiser, scorer) and the vision convolutions in bf16 (AMX / AVX-512 bf16 CPUs) or the Linear layers in
dynamic int8. ``torch.jit.optimize_for_inference``'s
MKL-DNN graph is not used: its artifact does not load back (``torch.jit.load`` fails on its constants).
"""

from __future__ import annotations

import copy
import json
import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Tuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lgdkit import __version__, jsonio
from lgdkit.errors import InputError, ModelFileError

log = logging.getLogger(__name__)
EXTRA_FILES = ("config.json", "export.json", "lgdkit_version.txt")
# Self-check tolerance (``grasp_set_distance(artifact, eager twin)``, pixels) per precision. The twin is the
# eager model with the same precision applied, so the check is the export's fidelity; what the precision costs
# against fp32 is measured separately (docs/benchmarks.md §5). bf16/int8 round differently in the frozen graph
# (measured when the twin did not yet fold its batch norms like the artifact, one source of that difference:
# 0.44 px on the default model in bf16), and the ten sampler steps amplify that; dynamic int8 takes each
# activation's quantisation scale from its range, which those changes move: 3-4 px measured (lower bounds), as
# far as int8 itself moves grasps from fp32 (5.5 px), hence its bound.
PRECISIONS = {"fp32": 1e-2, "bf16": 1.0, "int8": 8.0}
METHODS = ("infer", "attention", "encode_prompt", "infer_tokens")


class ExportedLGD(nn.Module):
    """The scripted entry points around an ``LGDCore`` with fixed sampler settings."""

    def __init__(self, core: nn.Module, steps: int, samples: int, ddpm: bool):
        super().__init__()
        self.core = core
        self.steps = steps
        self.samples = samples
        self.ddpm = ddpm

    def forward(self, image: Tensor, prompt: str, seed: int = 0) -> Tensor:
        with torch.no_grad():
            grasps, _ = self.core.infer(image, prompt, seed, self.steps, self.samples, self.ddpm)
        return grasps

    @torch.jit.export
    def attention(self, image: Tensor, prompt: str, seed: int = 0) -> Tensor:
        with torch.no_grad():
            _, attn = self.core.infer(image, prompt, seed, self.steps, self.samples, self.ddpm)
        return attn

    @torch.jit.export
    def infer(self, image: Tensor, prompt: str, seed: int = 0) -> Tuple[Tensor, Tensor]:
        """Grasps [K, 6] and the attention map [H, W] in one pass."""
        with torch.no_grad():
            out = self.core.infer(image, prompt, seed, self.steps, self.samples, self.ddpm)
        return out

    @torch.jit.export
    def encode_prompt(self, prompt: str) -> Tuple[Tensor, Tensor]:
        """The prompt's token states [1, L, Dt] and mask [1, L], for :meth:`infer_tokens`."""
        with torch.no_grad():
            out = self.core.encode_prompt(prompt)
        return out

    @torch.jit.export
    def infer_tokens(self, image: Tensor, tokens: Tensor, mask: Tensor, seed: int = 0) -> Tuple[Tensor, Tensor]:
        """= :meth:`infer` with the prompt already encoded by :meth:`encode_prompt`."""
        with torch.no_grad():
            out = self.core.infer_tokens(image, tokens, mask, seed, self.steps, self.samples, self.ddpm)
        return out


class Bf16Linear(nn.Module):
    """A Linear layer computing in bfloat16 (weights stored in bf16; input cast in, output cast back to the
    input's dtype): what CPU autocast does to ``linear``, written out because TorchScript does not record
    autocast."""

    def __init__(self, linear: nn.Linear):
        super().__init__()
        self.weight = nn.Parameter(linear.weight.detach().to(torch.bfloat16), requires_grad=False)
        b = linear.bias
        self.bias = None if b is None else nn.Parameter(b.detach().to(torch.bfloat16), requires_grad=False)
        self.in_features = linear.in_features
        self.out_features = linear.out_features

    def forward(self, x: Tensor) -> Tensor:
        return F.linear(x.to(torch.bfloat16), self.weight, self.bias).to(x.dtype)


def _plain_linears(core: nn.Module) -> list[str]:
    """Names of the Linear layers whose ``forward`` is what uses them: exact ``nn.Linear`` (not the attention
    blocks' out projections, whose weights ``MultiheadAttention`` reads itself), outside attention and
    transformer blocks, and not a layer its owner reads ``.weight`` of (``Denoiser.inp``)."""
    skip = (nn.MultiheadAttention, nn.TransformerEncoderLayer)
    names, owners = [], {}
    for name, mod in core.named_modules():
        for child_name, _ in mod.named_children():
            owners[f"{name}.{child_name}" if name else child_name] = mod
    for name, mod in core.named_modules():
        if type(mod) is not nn.Linear:
            continue
        parents = [owners.get(".".join(name.split(".")[:i])) for i in range(1, name.count(".") + 1)]
        if any(isinstance(p, skip) for p in parents):
            continue
        owner, leaf = owners.get(name), name.rsplit(".", 1)[-1]
        if leaf in getattr(owner, "weight_read_directly", ()):
            continue
        names.append(name)
    return names


def with_precision(core: nn.Module, precision: str) -> nn.Module:
    """A copy of ``core`` for inference at ``precision`` (fp32 | bf16 | int8); ``core`` is not changed.

    All precisions: the vision backbone's batch norms folded into its convolutions
    (:func:`lgdkit.model.vision.fold_batch_norms`, so that this eager twin computes with the artifact's very
    weights) and the backbone in channels-last memory format. fp32: the denoiser's per-step input layers fused
    (:meth:`lgdkit.model.lgd.Denoiser.fuse_for_inference`). bf16 and int8 (unfused) change the Linear layers
    of :func:`_plain_linears`: bf16 weights and matmuls, or dynamic int8 quantisation (int8 weights,
    activations quantised per call); bf16 also runs the vision backbone's (folded) convolutions in bf16
    (``VisionEncoder.to_bf16``). Everything else (int8's convolutions, attention, norms, the sampler) stays fp32.
    """
    if precision not in PRECISIONS:
        raise InputError(f"unknown precision {precision!r}: use one of {', '.join(PRECISIONS)}.")
    from lgdkit.model.vision import fold_batch_norms

    core = copy.deepcopy(core).eval()
    fold_batch_norms(core.vision)
    core.vision.to(memory_format=torch.channels_last)
    if precision == "fp32":  # the sampler's fused input layers (Denoiser); bf16 / int8 keep their Linear layers
        for mod in core.modules():
            if hasattr(mod, "fuse_for_inference"):
                mod.fuse_for_inference()
    names = _plain_linears(core)
    if precision == "bf16":
        if not torch.ops.mkldnn._is_mkldnn_bf16_supported():
            log.warning("this CPU has no native bf16 (AVX-512 bf16 / AMX): the bf16 export will be slow here")
        core.vision.to_bf16()  # the folded convolutions in bf16 (input cast in, features cast back)
        for name in names:
            parent_name, _, leaf = name.rpartition(".")
            parent = core.get_submodule(parent_name) if parent_name else core
            setattr(parent, leaf, Bf16Linear(getattr(parent, leaf)))
    elif precision == "int8":
        from torch.ao.quantization import default_dynamic_qconfig, quantize_dynamic

        core = quantize_dynamic(core, {n: default_dynamic_qconfig for n in names}, dtype=torch.qint8)
    core.precision = precision  # read by caches of what the core computes (lgdkit.prepare's prompt cache)
    return core


def script_exported(core: nn.Module, steps: int, samples: int, ddpm: bool) -> torch.jit.ScriptModule:
    """Script ``ExportedLGD`` around ``core`` and freeze it (weights and settings become constants, batch
    norm folds into the convolutions), keeping every entry point."""
    scripted = torch.jit.script(ExportedLGD(core, steps, samples, ddpm).eval())
    return torch.jit.freeze(scripted, preserved_attrs=list(METHODS))


EAGER_REPORT_BYTES = 512 * 1024
"""TorchScript's compiler (``torch.jit.load`` compiles the saved code again) builds an error report eagerly
for every value defined in only one branch of an ``if`` in a code file smaller than this, and lazily in a
larger one (``reportSourceLocation`` in torch/csrc/jit/frontend/ir_emitter.cpp; py-spy puts the eager
reports' time in ``StringCordView::find`` over the file's text). The frozen entry points hold thousands of
such values (the inlined tokenizer's temporaries), so a small model's code loaded several times slower than
a large model's (docs/deployment.md, "Load time")."""


def pad_code_for_fast_load(path, scripted: torch.jit.ScriptModule) -> bool:
    """Rewrite the TorchScript archive at ``path`` with the code file of ``scripted``'s class (where freezing
    puts every entry point) padded by a trailing comment to ``EAGER_REPORT_BYTES``, so that ``torch.jit.load``
    takes its lazy path; a file already that large is left alone. The records are copied unchanged otherwise
    (a comment at the end moves no source position). Returns whether it rewrote the file."""
    qualified = scripted._c._type().qualified_name()
    code = "code/" + "/".join(qualified.split(".")[:-1]) + ".py"
    reader = torch._C.PyTorchFileReader(str(path))
    records = reader.get_all_records()
    if code not in records or reader.get_record_size(code) >= EAGER_REPORT_BYTES:
        return False
    version = next(reader.get_record(v) for v in (".data/version", "version") if v in records)
    tmp = f"{path}.pad.tmp"  # still matches sweep_stale_tmp's pattern if killed here
    try:
        writer = torch._C.PyTorchFileWriter(tmp)
        writer.set_min_version(int(version))  # the writer writes the version record (and these) itself
        written_by_writer = {"version", ".data/version", "byteorder", ".data/serialization_id"}
        for name in records:
            if name in written_by_writer:
                continue
            data = reader.get_record(name)
            if name == code:
                note = (b"\n# Padding (lgdkit.export.pad_code_for_fast_load): below 512 KiB of code TorchScript"
                        b" builds an error report\n# for every value defined in one branch of an if, which"
                        b" made this file load several times slower.\n")
                fill = EAGER_REPORT_BYTES - len(data) - len(note)
                data = data + note + (b"#" * 99 + b"\n") * (fill // 100 + 1)
            writer.write_record(name, data, len(data))
        writer.write_end_of_file()
        del writer
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return True


def sample_image(size: int = 224) -> np.ndarray:
    """A deterministic test picture (gradient + two coloured blocks) for the self-check."""
    y, x = np.mgrid[0:size, 0:size]
    img = np.stack([x * 255 // size, y * 255 // size, np.full_like(x, 128)], -1).astype(np.uint8)
    img[size // 3:size // 2, size // 5:size // 2] = (220, 30, 30)
    img[size // 2:2 * size // 3, size // 2:4 * size // 5] = (30, 60, 220)
    return img


def check_out_path(out) -> Path:
    """The artifact path, checked before any work: not a folder, its parent a folder (or creatable)."""
    out = Path(out)
    if out.is_dir():
        raise InputError(f"--out {out} is a folder; give the artifact's file name, e.g. {out / 'lgd.ts'}.")
    if out.suffix != ".ts":
        hint = " (an AOTInductor package: --format pt2)" if out.suffix == ".pt2" else ""
        raise InputError(f"--out {out}: an export is a TorchScript file ending in .ts{hint}.")
    parent = next((p for p in [out.parent, *out.parent.parents] if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise InputError(f"--out {out}: {parent} is a file, not a folder.")
    return out


def _tmp_prefix(out: Path) -> str:
    return f".{out.name}.{os.getpid()}."


def sweep_stale_tmp(out: Path) -> list[Path]:
    """Remove the temporary files that killed exports to ``out`` left beside it (``.<name>.<pid>.*.tmp``, or
    ``.tmp.pt2`` for a pt2 export, whose process no longer runs); returns them. A SIGKILL cannot be caught, so
    this is how they go."""
    import re

    pattern = re.compile(re.escape(f".{out.name}.") + r"(\d+)\.[^/]*\.tmp(\.pt2)?$")
    removed = []
    try:
        entries = list(out.parent.iterdir())
    except OSError:
        return removed
    for p in entries:
        m = pattern.match(p.name)
        if not m or int(m[1]) == os.getpid() or _pid_alive(int(m[1])):
            continue
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    if removed:
        log.info("removed %d temporary file(s) of interrupted exports beside %s", len(removed), out)
    return removed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


class _TermAsInterrupt:
    """While exporting in the main thread, SIGTERM raises KeyboardInterrupt, so the temporary file is removed
    by the ``finally`` (SIGKILL cannot be caught: ``sweep_stale_tmp`` removes those leftovers later)."""

    def __enter__(self):
        import signal
        import threading

        self._old = None
        if threading.current_thread() is threading.main_thread():
            def handler(signum, frame):
                raise KeyboardInterrupt

            self._old = signal.signal(signal.SIGTERM, handler)
        return self

    def __exit__(self, *exc):
        import signal

        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old)


def load_for_export(model, text_weights, samples, steps, sampler) -> tuple:
    """The model an export is built from (a loaded LGD, "default" or a checkpoint path), on the CPU in eval
    mode, with its name and its checked sampler settings: ``(model, name, samples, steps, sampler)``. A path's
    settings are checked against its config before the load (a bad ``--samples`` costs no load)."""
    from lgdkit.model.config import check_sampling
    from lgdkit.model.io import load_model, read_config, resolve_model_dir

    if isinstance(model, str | Path):
        check_sampling(read_config(resolve_model_dir(model))[0], samples, steps, sampler)
        name = str(model)
        model = load_model(model, text_weights=text_weights)
    else:
        name = getattr(model, "model_dir", "in-memory")
    model = model.cpu().eval()
    samples, steps, sampler = check_sampling(model.cfg, samples, steps, sampler)
    return model, name, samples, steps, sampler


def export_model(model="default", out: str | os.PathLike = "export/lgd.ts", steps: int | None = None,
                 samples: int | None = None, sampler: str = "ddim", tolerance_px: float | None = None,
                 text_weights: str | None = None, check_prompt: str = "grasp the red block",
                 precision: str = "fp32") -> dict:
    """Script, freeze, save (atomically), reload and check the artifact against the eager model.

    ``precision``: fp32 | bf16 | int8 (:func:`with_precision`); the check compares with the eager model at the
    same precision, within ``tolerance_px`` (default: ``PRECISIONS[precision]``) by ``grasp_set_distance`` (the
    rows paired whatever their order), and reports that distance from the fp32 eager model too
    (``max_abs_diff_vs_fp32``). Returns a report with the artifact path, size,
    the differences and timings. Raises ``ModelFileError`` when the reloaded artifact differs from its eager
    twin above the tolerance.
    """
    if precision not in PRECISIONS:
        raise InputError(f"unknown precision {precision!r}: use one of {', '.join(PRECISIONS)}.")
    tolerance_px = PRECISIONS[precision] if tolerance_px is None else tolerance_px

    out = check_out_path(out)
    if not (isinstance(tolerance_px, int | float) and 0 <= tolerance_px < float("inf")):
        raise InputError(f"--tolerance must be a finite number >= 0, not {tolerance_px!r}.")
    model, name, samples, steps, sampler = load_for_export(model, text_weights, samples, steps, sampler)
    cfg = model.cfg
    ddpm = sampler == "ddpm"
    t0 = time.perf_counter()
    twin = with_precision(model.core, precision)
    scripted = script_exported(twin, steps, samples, ddpm)
    extra = {"config.json": json.dumps(cfg.to_dict(), sort_keys=True),
             "export.json": json.dumps({"steps": steps, "samples": samples, "sampler": sampler, "model": name,
                                        "image_size": cfg.image_size, "precision": precision}),
             "lgdkit_version.txt": __version__}
    out.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_tmp(out)
    with _TermAsInterrupt():
        fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(out), suffix=".tmp", dir=out.parent)
        os.close(fd)
        try:
            worst, worst_fp32, script_s = _save_and_check(scripted, tmp, extra, model, twin, cfg, check_prompt,
                                                          samples, steps, sampler, tolerance_px, t0)
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's file is private (0600); a deployed file is for reading
            os.replace(tmp, out)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return {"artifact": str(out), "artifact_mb": round(out.stat().st_size / 2**20, 1), "max_abs_diff": worst,
            "tolerance": tolerance_px, "precision": precision, "max_abs_diff_vs_fp32": worst_fp32,
            "steps": steps, "samples": samples, "sampler": sampler, "model": name,
            "script_and_save_s": round(script_s, 1), "lgdkit_version": __version__}


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_ppm(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write uint8 RGB ``[H, W, 3]`` as a binary PPM (P6), the format every build of the C++ runner reads."""
    image = np.ascontiguousarray(image, dtype=np.uint8)
    path = Path(path)
    path.write_bytes(f"P6\n{image.shape[1]} {image.shape[0]}\n255\n".encode() + image.tobytes())
    return path


RUNNER_SOURCES = Path(__file__).resolve().parent.parent / "export"
"""export/ of the lgdkit sources: the C++ runner's CMakeLists.txt and lgd_runner.cpp (absent in a wheel)."""


def built_runner() -> Path | None:
    """The C++ runner built from the sources (``make runner``: export/build/lgd_runner), or None."""
    exe = RUNNER_SOURCES / "build" / "lgd_runner"
    return exe if exe.is_file() and os.access(exe, os.X_OK) else None


def runner_latency(runner, artifact, image: np.ndarray, prompt: str, threads: int, runs: int, warmup: int,
                   seed: int = 0, timeout_s: float = 600.0) -> dict:
    """p50 / p95 (ms) of the C++ runner on ``artifact``: its timing mode (``--runs``) on ``image`` (written
    as a PPM beside the artifact) and ``prompt`` at ``threads`` threads, in a process of its own.
    -> {"prompt each call": {"p50_ms", "p95_ms"}, "cached prompt": {...}}; ModelFileError (one sentence)
    when the runner fails or prints something else."""
    import subprocess

    artifact = Path(artifact)
    picture = write_ppm(artifact.with_name(artifact.stem + "_bench.ppm"), image)
    cmd = [str(runner), str(artifact), str(picture), prompt, "--seed", str(seed), "--threads", str(threads),
           "--runs", str(runs), "--warmup", str(warmup)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired) as err:
        raise ModelFileError(f"the C++ runner {runner} did not run ({err.__class__.__name__}).") from None
    last = (done.stderr.strip().splitlines() or ["no message"])[-1]
    if done.returncode != 0:
        raise ModelFileError(f"the C++ runner {runner} failed (exit {done.returncode}): {last[:200]}")
    try:
        lat = json.loads(done.stdout.strip().splitlines()[-1])["latency_ms"]
    except (ValueError, IndexError, KeyError, TypeError):
        raise ModelFileError(f"the C++ runner {runner} printed no latency_ms: rebuild it (`make runner`).") from None
    names = {"prompt_each_call": "prompt each call", "cached_prompt": "cached prompt"}
    return {names[k]: {"p50_ms": round(float(v["p50"]), 1), "p95_ms": round(float(v["p95"]), 1)}
            for k, v in lat.items() if k in names}


def runner_next_step(artifact: str | os.PathLike, prompt: str = "grasp the red block") -> str:
    """The command to build (if not built) and run the C++ runner on ``artifact``, as it runs on this machine:
    this interpreter's torch for cmake, and a PPM picture beside the artifact (a runner built without OpenCV
    reads only PPM/PGM), written here from :func:`sample_image`."""
    import shlex
    import sys

    artifact = Path(artifact)
    picture = write_ppm(artifact.with_name(artifact.stem + "_sample.ppm"), sample_image(224))
    src = RUNNER_SOURCES
    run = f"{shlex.quote(str(src / 'build' / 'lgd_runner'))} {shlex.quote(str(artifact))} " \
          f"{shlex.quote(str(picture))} {shlex.quote(prompt)}"
    if not (src / "CMakeLists.txt").is_file():
        return (f"build the C++ runner from export/ of the lgdkit sources (docs/deployment.md), then run: "
                f"lgd_runner {shlex.quote(str(artifact))} {shlex.quote(str(picture))} {shlex.quote(prompt)}")
    if (src / "build" / "lgd_runner").is_file():
        return run
    build = shlex.quote(str(src / "build"))
    return (f"cmake -S {shlex.quote(str(src))} -B {build} -DPython3_EXECUTABLE={shlex.quote(sys.executable)} && "
            f"cmake --build {build} -j 2 && {run}")


def grasp_set_distance(a: np.ndarray, b: np.ndarray) -> float:
    """How far apart two sets of grasp rows ``[K, 6]`` (x, y, w, h, θ, score) are, whatever their order: the
    largest entry-wise |difference| (θ modulo π) over a one-to-one pairing of the rows, each step pairing the
    two closest rows left (a valid pairing, so the figure bounds the best pairing's from above).

    The rows are sorted by score, and scores that tie or nearly tie (common in bf16 and int8, and possible in
    fp32) may come out in either order: compared row by row, two such exports differ by the distance between
    two different grasps (31 px measured on the default model in bf16) although each grasp is where the other
    put it (0.44 px). Shapes must match."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape or a.ndim != 2:
        raise ValueError(f"grasp sets of shapes {a.shape} and {b.shape} cannot be paired")
    if a.size == 0:
        return 0.0
    diff = np.abs(a[:, None, :] - b[None, :, :])
    diff[..., 4] = np.abs(np.remainder(a[:, None, 4] - b[None, :, 4] + np.pi / 2, np.pi) - np.pi / 2)
    cost = diff.max(-1)
    worst, left = 0.0, len(a)
    free_a, free_b = np.ones(len(a), bool), np.ones(len(b), bool)
    for flat in np.argsort(cost, axis=None, kind="stable"):
        i, j = divmod(int(flat), len(b))
        if free_a[i] and free_b[j]:
            worst = max(worst, float(cost[i, j]))
            free_a[i] = free_b[j] = False
            left -= 1
            if not left:
                break
    return worst


def _save_and_check(scripted, tmp, extra, model, twin, cfg, check_prompt, samples, steps, sampler, tolerance_px,
                    t0) -> tuple[float, float, float]:
    """Save the artifact to ``tmp`` and check the reloaded bytes against its eager twin (the core at the same
    precision): (``grasp_set_distance`` to the twin, to the fp32 eager model, seconds)."""
    torch.jit.save(scripted, tmp, _extra_files=extra)
    pad_code_for_fast_load(tmp, scripted)
    script_s = time.perf_counter() - t0
    # self-check on the saved bytes, before the artifact replaces anything
    reloaded, _ = load_exported(tmp)
    img = sample_image(max(64, cfg.image_size))
    timg = torch.from_numpy(img)
    worst = worst_fp32 = 0.0
    for seed in (0, 1):
        with torch.no_grad():
            got = reloaded(timg, check_prompt, seed).float().numpy()
            want = twin.infer(timg, check_prompt, seed, steps, samples, sampler == "ddpm")[0].float().numpy()
        fp32 = model.predict(img, check_prompt, samples=samples, steps=steps, seed=seed, sampler=sampler).grasps
        if got.shape != want.shape:
            raise ModelFileError(f"export check failed: artifact returned {got.shape}, eager {want.shape}.")
        worst = max(worst, grasp_set_distance(got, want))
        worst_fp32 = max(worst_fp32, grasp_set_distance(got, fp32))
    if not worst <= tolerance_px:
        raise ModelFileError(f"export check failed: artifact differs from the eager model by {worst:.3g} "
                             f"(tolerance {tolerance_px}).")
    return worst, worst_fp32, script_s


def load_exported(path) -> tuple[torch.jit.ScriptModule, dict]:
    """Load an lgdkit TorchScript export; ``ModelFileError`` for anything else (another model, a corrupt file)."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path} not found: pass the .ts file written by `lgdkit export`.")
    files = {k: "" for k in EXTRA_FILES}
    try:
        module = torch.jit.load(str(path), map_location="cpu", _extra_files=files)
    except Exception as err:  # torch raises RuntimeError / ValueError variants for non-TorchScript files
        raise ModelFileError(f"{path} is not a TorchScript file ({err.__class__.__name__}).") from None
    files = {k: v.decode("utf-8", "replace") if isinstance(v, bytes) else v for k, v in files.items()}
    if not files["lgdkit_version.txt"] or not files["config.json"]:
        raise ModelFileError(f"{path} is TorchScript but not an lgdkit export (no embedded lgdkit config).")
    from lgdkit.model.config import LGDConfig, check_sampling

    config = jsonio.loads(files["config.json"], f"the config.json inside {path}", ModelFileError)
    cfg = LGDConfig.from_dict(config, where=f"the config.json inside {path}")
    export = jsonio.loads(files["export.json"] or "{}", f"the export.json inside {path}", ModelFileError)
    if not isinstance(export, dict):
        raise ModelFileError(f"the export.json inside {path} must be a JSON object.")
    try:
        check_sampling(cfg, export.get("samples"), export.get("steps"), export.get("sampler"))
    except InputError as err:
        raise ModelFileError(f"the export.json inside {path}: {err}") from None
    if not hasattr(module, "infer"):
        raise ModelFileError(f"{path} has no infer() method: not an lgdkit export (re-export it with "
                             "`lgdkit export`).")
    meta = {"config": config, "export": export, "lgdkit_version": files["lgdkit_version.txt"]}
    return module, meta


class ExportedPredictor:
    """``predict(image, prompt, ...)`` over a TorchScript export, so detect and the robot loop can use one."""

    def __init__(self, path):
        import dataclasses

        from lgdkit.model.config import LGDConfig, check_sampling

        self.module, self.meta = load_exported(path)
        self.model_dir = str(path)
        cfg = LGDConfig.from_dict(self.meta["config"], where=f"the config.json inside {path}")
        export = self.meta["export"]
        self._samples, steps, self.sampler = check_sampling(cfg, export.get("samples"), export.get("steps"),
                                                            export.get("sampler"))
        # what this artifact runs (its K and steps are baked in): the config eval and detect read defaults from
        self.cfg = dataclasses.replace(cfg, samples=self._samples, steps=steps, sampler=self.sampler)
        self.precision = str(export.get("precision", "fp32"))  # `lgdkit export --precision`'s (eval reports it)
        from lgdkit.model.lgd import PromptCache

        self.prompt_cache = PromptCache()

    def check_settings(self, samples=None, steps=None, sampler=None) -> None:
        """InputError (one sentence) when a caller asks for sampler settings other than the ones baked into the
        artifact: K, the DDIM steps and the sampler are constants of the exported graph."""
        asked = {"--samples": (samples, self._samples), "--steps": (steps, self.cfg.steps),
                 "--sampler": (sampler, self.sampler)}
        if self.sampler == "ddpm":  # DDPM runs all T steps whatever the steps setting
            asked.pop("--steps")
        for flag, (want, baked) in asked.items():
            if want is not None and want != baked:
                raise InputError(f"{self.model_dir} was exported with {flag} {baked}; re-export it with "
                                 f"`lgdkit export {flag} {want}`, or leave {flag} out.")

    def encode_prompt(self, prompt: str):
        """The prompt's encoding by the artifact, kept in ``prompt_cache`` for the next calls with the same
        prompt (older exports, without ``encode_prompt``, encode it in every call: the prompt itself is
        returned)."""
        if not hasattr(self.module, "infer_tokens"):
            return prompt
        with torch.no_grad():
            return self.prompt_cache.get(prompt, self.module.encode_prompt)

    def predict(self, image, prompt: str, samples=None, steps=None, seed=0, top_k=None, sampler=None,
                prompt_cache=None):
        from lgdkit.model.lgd import Prediction

        self.check_settings(samples, steps, sampler)
        t0 = time.perf_counter()
        img = torch.as_tensor(np.ascontiguousarray(image))
        seed = 0 if seed is None else int(seed)
        from lgdkit.model.lgd import check_outputs

        with torch.no_grad():
            try:
                if hasattr(self.module, "infer_tokens"):  # older exports have infer() only
                    tokens, mask = prompt_cache if isinstance(prompt_cache, tuple) else self.encode_prompt(prompt)
                    out = self.module.infer_tokens(img, tokens, mask, seed)
                else:
                    out = self.module.infer(img, prompt, seed)
            except torch.jit.Error as err:  # an exception raised inside the scripted code
                first = (str(err).strip().splitlines() or ["no message"])[-1]
                raise ModelFileError(f"{self.model_dir} failed on this input: {first[:200]}") from None
        if not (isinstance(out, tuple) and len(out) == 2 and all(isinstance(t, torch.Tensor) for t in out)):
            raise ModelFileError(f"{self.model_dir}: infer() must return (grasps, attention) tensors.")
        g, attn = check_outputs(out[0].float(), out[1].float(), self._samples, tuple(img.shape[:2]), self.model_dir)
        if top_k is not None:
            g = g[:top_k]
        return Prediction(g, attn, {"total": (time.perf_counter() - t0) * 1e3})
