"""``lgdkit export``: one self-contained TorchScript file for edge robots, checked against the eager model.

The artifact's ``forward(image: Tensor[H, W, 3] uint8, prompt: str, seed: int = 0) -> Tensor[K, 6]`` runs the
whole inference path inside TorchScript: WordPiece tokenizer, MiniLM, vision backbone, fusion, the DDIM (or
DDPM) sampler with its counter-based noise, ranking, letterbox pre-processing and the mapping back to the
original pixels. Rows are (x, y, w, h, θ, score), best first, in the convention of ``lgdkit detect --json``.
``attention(image, prompt, seed)`` returns the prompt's attention map [H, W]. ``config.json``,
``export.json`` (steps, samples, sampler) and ``lgdkit_version.txt`` travel in ``_extra_files``.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Tuple

import numpy as np
import torch
from torch import Tensor, nn

from lgdkit import __version__, jsonio
from lgdkit.errors import InputError, ModelFileError

log = logging.getLogger(__name__)
EXTRA_FILES = ("config.json", "export.json", "lgdkit_version.txt")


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
        raise InputError(f"--out {out}: an export is a TorchScript file ending in .ts.")
    parent = next((p for p in [out.parent, *out.parent.parents] if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise InputError(f"--out {out}: {parent} is a file, not a folder.")
    return out


def _tmp_prefix(out: Path) -> str:
    return f".{out.name}.{os.getpid()}."


def sweep_stale_tmp(out: Path) -> list[Path]:
    """Remove the temporary files that killed exports to ``out`` left beside it (``.<name>.<pid>.*.tmp``
    whose process no longer runs); returns them. A SIGKILL cannot be caught, so this is how they go."""
    import re

    pattern = re.compile(re.escape(f".{out.name}.") + r"(\d+)\.[^/]*\.tmp$")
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


def export_model(model="default", out: str | os.PathLike = "export/lgd.ts", steps: int | None = None,
                 samples: int | None = None, sampler: str = "ddim", tolerance_px: float = 1e-2,
                 text_weights: str | None = None, check_prompt: str = "grasp the red block") -> dict:
    """Script, save (atomically), reload and check the artifact against the eager model.

    Returns a report with the artifact path, size, the max |difference| of the check and timings.
    Raises ``ModelFileError`` when the reloaded artifact differs from the eager model above ``tolerance_px``.
    """
    from lgdkit.model.config import check_sampling
    from lgdkit.model.io import load_model, read_config, resolve_model_dir

    out = check_out_path(out)
    if not (isinstance(tolerance_px, int | float) and 0 <= tolerance_px < float("inf")):
        raise InputError(f"--tolerance must be a finite number >= 0, not {tolerance_px!r}.")
    if isinstance(model, str | Path):  # the sampler settings are checked against the config before the load
        check_sampling(read_config(resolve_model_dir(model))[0], samples, steps, sampler)
    if isinstance(model, str | Path):
        name = str(model)
        model = load_model(model, text_weights=text_weights)
    else:
        name = getattr(model, "model_dir", "in-memory")
    model = model.cpu().eval()
    cfg = model.cfg
    samples, steps, sampler = check_sampling(cfg, samples, steps, sampler)
    ddpm = sampler == "ddpm"
    t0 = time.perf_counter()
    scripted = torch.jit.script(ExportedLGD(model.core, steps, samples, ddpm))
    extra = {"config.json": json.dumps(cfg.to_dict(), sort_keys=True),
             "export.json": json.dumps({"steps": steps, "samples": samples, "sampler": sampler, "model": name,
                                        "image_size": cfg.image_size}),
             "lgdkit_version.txt": __version__}
    out.parent.mkdir(parents=True, exist_ok=True)
    sweep_stale_tmp(out)
    with _TermAsInterrupt():
        fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(out), suffix=".tmp", dir=out.parent)
        os.close(fd)
        try:
            worst, script_s = _save_and_check(scripted, tmp, extra, model, cfg, check_prompt, samples, steps,
                                              sampler, tolerance_px, t0)
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's file is private (0600); a deployed file is for reading
            os.replace(tmp, out)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return {"artifact": str(out), "artifact_mb": round(out.stat().st_size / 2**20, 1), "max_abs_diff": worst,
            "tolerance": tolerance_px, "steps": steps, "samples": samples, "sampler": sampler, "model": name,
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


def runner_next_step(artifact: str | os.PathLike, prompt: str = "grasp the red block") -> str:
    """The command to build (if not built) and run the C++ runner on ``artifact``, as it runs on this machine:
    this interpreter's torch for cmake, and a PPM picture beside the artifact (a runner built without OpenCV
    reads only PPM/PGM), written here from :func:`sample_image`."""
    import shlex
    import sys

    artifact = Path(artifact)
    picture = write_ppm(artifact.with_name(artifact.stem + "_sample.ppm"), sample_image(224))
    src = Path(__file__).resolve().parent.parent / "export"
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


def _save_and_check(scripted, tmp, extra, model, cfg, check_prompt, samples, steps, sampler, tolerance_px,
                    t0) -> tuple[float, float]:
    """Save the artifact to ``tmp`` and check the reloaded bytes against the eager model: (max |diff|, s)."""
    torch.jit.save(scripted, tmp, _extra_files=extra)
    script_s = time.perf_counter() - t0
    # self-check on the saved bytes, before the artifact replaces anything
    reloaded, _ = load_exported(tmp)
    img = sample_image(max(64, cfg.image_size))
    worst = 0.0
    for seed in (0, 1):
        with torch.no_grad():
            got = reloaded(torch.from_numpy(img), check_prompt, seed).numpy()
        want = model.predict(img, check_prompt, samples=samples, steps=steps, seed=seed, sampler=sampler).grasps
        if got.shape != want.shape:
            raise ModelFileError(f"export check failed: artifact returned {got.shape}, eager {want.shape}.")
        worst = max(worst, float(np.abs(got - want).max()))
    if not worst <= tolerance_px:
        raise ModelFileError(f"export check failed: artifact differs from the eager model by {worst:.3g} "
                             f"(tolerance {tolerance_px}).")
    return worst, script_s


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
        self.module, self.meta = load_exported(path)
        self.model_dir = str(path)
        self._samples = int(self.meta["export"].get("samples") or self.meta["config"]["samples"])

    def encode_prompt(self, prompt: str):
        return prompt  # the artifact encodes the prompt itself

    def predict(self, image, prompt: str, samples=None, steps=None, seed=0, top_k=None, sampler=None,
                prompt_cache=None):
        from lgdkit.model.lgd import Prediction

        t0 = time.perf_counter()
        img = torch.as_tensor(np.ascontiguousarray(image))
        seed = 0 if seed is None else int(seed)
        from lgdkit.model.lgd import check_outputs

        with torch.no_grad():
            try:
                out = self.module.infer(img, prompt, seed)
            except torch.jit.Error as err:  # an exception raised inside the scripted code
                first = (str(err).strip().splitlines() or ["no message"])[-1]
                raise ModelFileError(f"{self.model_dir} failed on this input: {first[:200]}") from None
        if not (isinstance(out, tuple) and len(out) == 2 and all(isinstance(t, torch.Tensor) for t in out)):
            raise ModelFileError(f"{self.model_dir}: infer() must return (grasps, attention) tensors.")
        g, attn = check_outputs(out[0], out[1], self._samples, tuple(img.shape[:2]), self.model_dir)
        if top_k is not None:
            g = g[:top_k]
        return Prediction(g, attn, {"total": (time.perf_counter() - t0) * 1e3})
