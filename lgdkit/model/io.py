"""Checkpoints: ``config.json`` + ``model.safetensors`` (plain tensors, no pickles).

Weights that come from installed pretrained packages and are not trained (the frozen text encoder, a frozen
backbone) are not stored: the loader rebuilds them from the packages, so a default model stays small.
``load_model("default")`` reads the embedded model under ``lgdkit/assets/default``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import torch

from lgdkit import __version__, jsonio
from lgdkit.errors import ModelFileError
from lgdkit.model.config import LGDConfig

ASSETS = Path(__file__).resolve().parent.parent / "assets"
DEFAULT_MODEL = ASSETS / "default"
FORMAT_VERSION = 1


def trainable_state(model) -> dict:
    """The state dict minus the frozen pretrained prefixes (and non-persistent buffers)."""
    skip = tuple(model.frozen_prefixes())
    return {k: v for k, v in model.state_dict().items() if not k.startswith(skip)}


def write_model_dir(model, out_dir, dtype: torch.dtype | None = None, extra: dict | None = None,
                    state: dict | None = None, extra_writer=None) -> Path:
    """Write ``config.json`` + ``model.safetensors`` into ``out_dir`` atomically (temp dir + rename)."""
    from safetensors.torch import save_file

    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=out_dir.name + ".tmp", dir=out_dir.parent))
    try:
        sd = state if state is not None else trainable_state(model)
        tensors = {k: (v.to(dtype) if dtype is not None and v.is_floating_point() else v).detach().cpu().contiguous()
                   for k, v in sd.items()}
        save_file(tensors, str(tmp / "model.safetensors"),
                  metadata={"format": "lgdkit", "format_version": str(FORMAT_VERSION), "lgdkit": __version__})
        meta = {"format": "lgdkit", "format_version": FORMAT_VERSION, "lgdkit_version": __version__,
                "config": model.cfg.to_dict()}
        meta.update(extra or {})
        (tmp / "config.json").write_text(json.dumps(meta, indent=2, sort_keys=True))
        if extra_writer is not None:
            extra_writer(tmp)  # more files that must land atomically with the weights
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; a checkpoint (or packaged asset) is for reading
        for f in tmp.iterdir():
            os.chmod(f, 0o644)
        replace_dir(tmp, out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return out_dir


def replace_dir(src: Path, dst: Path) -> None:
    """Atomically put directory ``src`` at ``dst`` (the old one, if any, is kept until the swap is done)."""
    old = dst.with_name(dst.name + ".old")
    if dst.exists():
        if old.exists():
            shutil.rmtree(old)
        os.replace(dst, old)
    os.replace(src, dst)
    if old.exists():
        shutil.rmtree(old, ignore_errors=True)


def resolve_model_dir(name_or_path) -> Path:
    if str(name_or_path) == "default":
        if not (DEFAULT_MODEL / "config.json").exists():
            raise ModelFileError("the embedded default model is not installed in this lgdkit build "
                                 "(run `make default-model`, or pass --model PATH).")
        return DEFAULT_MODEL
    p = Path(name_or_path)
    if p.is_dir() and not (p / "config.json").exists() and (p / "checkpoint" / "config.json").exists():
        p = p / "checkpoint"  # a training run directory
    if not p.exists():
        raise ModelFileError(f"model '{name_or_path}' not found: pass 'default' or a checkpoint directory.")
    if p.is_file():
        kind = {".ts": "a TorchScript export", ".pt2": "a pt2 (AOTInductor) export"}.get(p.suffix)
        export = f" ({kind} is opened by lgdkit.load_model)" if kind else ""
        raise ModelFileError(f"{p} is a file: a checkpoint is a directory with config.json and "
                             f"model.safetensors{export}.")
    return p


def read_config(model_dir: Path) -> tuple[LGDConfig, dict]:
    if not (model_dir / "config.json").exists():
        raise ModelFileError(f"{model_dir} has no config.json: not an lgdkit checkpoint.")
    meta = jsonio.read_json(model_dir / "config.json", "model config", ModelFileError)
    return config_from_meta(meta, f"{model_dir}/config.json"), meta


def config_from_meta(meta, where: str) -> LGDConfig:
    """The LGDConfig of a checkpoint's parsed config.json; its
    ``format``, ``format_version`` and every config field are checked (``LGDConfig.from_dict``)."""
    if not isinstance(meta, dict) or meta.get("format") != "lgdkit" or not isinstance(
            meta.get("config"), dict):
        raise ModelFileError(f"{where} is not an lgdkit model config.")
    version = meta.get("format_version", FORMAT_VERSION)
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise ModelFileError(f"{where}: format_version must be a positive integer, not {version!r}.")
    if version > FORMAT_VERSION:
        raise ModelFileError(f"{where} was written by a newer lgdkit (format {version}); "
                             f"this is lgdkit {__version__}.")
    return LGDConfig.from_dict(meta["config"], where=where)


def load_model(name_or_path="default", device: str = "cpu", text_weights: str | None = None):
    """Rebuild an LGD model from a checkpoint directory (or ``"default"``); needs no other flags. A TorchScript
    export is ``lgdkit.load_model``'s to open."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from lgdkit.model.lgd import LGD

    model_dir = resolve_model_dir(name_or_path)
    cfg, _ = read_config(model_dir)
    from lgdkit.device import resolve_device

    device = resolve_device(device)  # auto | cpu | cuda | cuda:N
    model = LGD(cfg, text_weights=text_weights)
    try:
        tensors = load_file(str(model_dir / "model.safetensors"))
    except FileNotFoundError:
        raise ModelFileError(f"{model_dir} has no model.safetensors.") from None
    except (SafetensorError, OSError, ValueError) as err:
        raise ModelFileError(f"{model_dir}/model.safetensors is corrupted ({err}).") from None
    expected = trainable_state(model)
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(model.state_dict()))
    if missing or unexpected:
        raise ModelFileError(f"{model_dir} does not match its config ({len(missing)} missing, {len(unexpected)} "
                             f"unexpected tensors, e.g. {(missing or unexpected)[0]}).")
    sd = model.state_dict()
    for k, v in tensors.items():
        if sd[k].shape != v.shape:
            raise ModelFileError(f"{model_dir}: tensor {k} has shape {tuple(v.shape)}, "
                                 f"config says {tuple(sd[k].shape)}.")
        if sd[k].is_floating_point() != v.is_floating_point() or (not v.is_floating_point() and v.dtype != sd[k].dtype):
            raise ModelFileError(f"{model_dir}: tensor {k} is {str(v.dtype).replace('torch.', '')}, the model needs "
                                 f"{str(sd[k].dtype).replace('torch.', '')}.")
        if v.is_floating_point() and not bool(torch.isfinite(v).all()):
            raise ModelFileError(f"{model_dir}: tensor {k} holds NaN or infinite values.")
        sd[k] = v.to(sd[k].dtype)
    model.load_state_dict(sd)
    model.model_dir = str(model_dir)
    return model.to(device).eval()


def pack_model(src, dst=DEFAULT_MODEL, dtype: torch.dtype = torch.float16, samples: int | None = None) -> Path:
    """Copy a checkpoint's inference weights (the EMA weights, without training state) to ``dst``, in
    ``dtype`` (fp16 halves the embedded default model; loading casts back to float32); ``samples`` sets the
    packed model's default K."""
    model = load_model(src)
    if samples is not None:
        model.cfg.samples = int(samples)
    meta = jsonio.read_json(resolve_model_dir(src) / "config.json", "model config", ModelFileError)
    extra = {k: v for k, v in meta.items() if k not in ("format", "format_version", "lgdkit_version", "config")}
    extra["packed_from"] = str(src)
    return write_model_dir(model, dst, dtype=dtype, extra=extra)


if __name__ == "__main__":  # python -m lgdkit.model.io SRC [DST] [SAMPLES]: pack a checkpoint as the default model
    import sys

    print(pack_model(sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else DEFAULT_MODEL,
                     samples=int(sys.argv[3]) if len(sys.argv) > 3 else None))
