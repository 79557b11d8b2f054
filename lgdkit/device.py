"""``--device``: auto | cpu | cuda | cuda:N, resolved once to a torch device string."""

from __future__ import annotations

import re

from lgdkit.errors import NotAvailableError

DEVICE_HELP = "auto (a CUDA GPU when one is usable, else cpu; the default), cpu, cuda or cuda:N"


def resolve_device(name: str | None = "auto") -> str:
    """``"cpu"``, ``"cuda:N"`` for what ``name`` asks; NotAvailableError when it asks for a GPU that is not here
    and InputError for a name that is no device."""
    import torch

    from lgdkit.errors import InputError

    text = "auto" if name is None else str(name).strip().lower()
    if text == "auto":
        return "cuda:0" if torch.cuda.is_available() else "cpu"
    if text == "cpu":
        return "cpu"
    m = re.fullmatch(r"cuda(?::(\d+))?", text)
    if not m:
        raise InputError(f"--device must be auto, cpu, cuda or cuda:N, got '{name}'.")
    if not torch.cuda.is_available():
        raise NotAvailableError(f"--device {name}: no CUDA GPU is usable here (torch {torch.__version__}).")
    index, count = int(m.group(1) or 0), torch.cuda.device_count()
    if index >= count:
        raise NotAvailableError(f"--device {name}: this machine has {count} CUDA GPU(s), cuda:0 to cuda:{count - 1}.")
    return f"cuda:{index}"
