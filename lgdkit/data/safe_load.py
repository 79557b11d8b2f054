"""Loading files that come from the internet without running their code.

A ``.pkl`` file can execute anything when unpickled, and a ``.pt`` file is a pickle inside a zip. These
loaders accept plain data only and refuse the rest with a DataFormatError naming the file.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from lgdkit.errors import DataFormatError

_PLAIN_TYPES = (str, list, tuple, dict, int, float, bool, type(None))


class _Refused(pickle.UnpicklingError):
    """The pickle asks for something other than plain data."""


class _PlainDataUnpickler(pickle.Unpickler):
    """An unpickler that resolves no global at all.

    str, list, tuple, dict, int, float, bool and None are built by pickle opcodes without looking up any
    class, so refusing every global leaves exactly those; anything else (``os.system`` in a ``__reduce__``,
    a numpy array, a set, a custom class) needs a global and is refused before it can run.
    """

    def find_class(self, module: str, name: str):
        raise _Refused(f"it refers to {module}.{name}")

    def persistent_load(self, pid):
        raise _Refused("it uses persistent ids")


def _check_plain(obj, depth: int = 0) -> None:
    if depth > 100:
        raise _Refused("it nests too deeply")
    if not isinstance(obj, _PLAIN_TYPES):
        raise _Refused(f"it holds a {type(obj).__name__}")
    if isinstance(obj, (list, tuple)):
        for v in obj:
            _check_plain(v, depth + 1)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            _check_plain(k, depth + 1)
            _check_plain(v, depth + 1)


def load_pickle_restricted(path) -> object:
    """Unpickle ``path`` allowing only str/list/tuple/dict/int/float/bool/None (nested); refuse anything else.

    Raises DataFormatError naming the file when it holds, or tries to build, any other object.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise DataFormatError(f"cannot read {path}: {err.strerror or err}.") from None
    try:
        obj = _PlainDataUnpickler(io.BytesIO(data)).load()
        _check_plain(obj)
    except _Refused as err:
        raise DataFormatError(f"refused to load {path}: only plain data (str, list, tuple, dict, numbers) is "
                              f"allowed in a .pkl file, and {err}.") from None
    except Exception as err:  # truncated or garbage bytes raise all sorts (EOFError, ValueError, ...)
        raise DataFormatError(f"{path} is not a readable pickle file ({type(err).__name__}).") from None
    return obj


def load_tensor_file(path):
    """``torch.load(path, weights_only=True)`` on the CPU; a file that needs more is refused with a clear error.

    ``weights_only`` lets through tensors and plain containers only, never code or arbitrary classes.
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise DataFormatError(f"{path} is missing.")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else "unsafe content"
        raise DataFormatError(f"refused to load {path}: it holds more than tensors and plain data "
                              f"(weights_only load failed: {first[:160]}).") from None
    except Exception as err:
        raise DataFormatError(f"{path} is not a readable PyTorch tensor file ({type(err).__name__}).") from None


def load_npy(path) -> np.ndarray:
    """``np.load`` of a ``.npy`` file with pickles disallowed (an object array is refused)."""
    path = Path(path)
    try:
        return np.load(path, allow_pickle=False)
    except ValueError as err:
        raise DataFormatError(f"refused to load {path}: {err}.") from None
    except Exception as err:
        raise DataFormatError(f"{path} is not a readable .npy file ({type(err).__name__}).") from None
