"""Loading files that come from the internet without running their code.

A ``.pkl`` file can execute anything when unpickled, and a ``.pt`` file is a pickle inside a zip. These
loaders accept plain data only and refuse the rest with a DataFormatError naming the file.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from lgdkit.errors import DataFormatError, InputError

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


MAX_PICKLE_DEPTH = 100
"""Deepest nesting of containers accepted in a .pkl (Grasp-Anything's nest 2 levels)."""
MAX_PICKLE_BYTES = 64 * 2**20
"""Largest .pkl read (the biggest Grasp-Anything split list is a few hundred KB)."""


def _children(o) -> list:
    return [x for kv in o.items() for x in kv] if isinstance(o, dict) else list(o)


def _check_plain(obj) -> None:
    """Refuse anything but plain data, a container that holds itself, and nesting deeper than
    ``MAX_PICKLE_DEPTH`` along any path.

    One depth-first pass without recursion that visits each container once however often it is referenced
    (pickle's memo lets one list fill both slots of the next level, 60 levels deep, in a few hundred bytes:
    walking the tree that describes would take 2^60 steps). Each container's height is remembered, so the
    longest path is known in time linear in the number of distinct objects, itself bounded by the file size.
    """
    if not isinstance(obj, _PLAIN_TYPES):
        raise _Refused(f"it holds a {type(obj).__name__}")
    if not isinstance(obj, (list, tuple, dict)):
        return
    height: dict[int, int] = {}  # id(container) -> levels of containers from it down, itself included
    on_path = {id(obj)}
    stack = [[obj, iter(_children(obj)), 0]]  # [container, its remaining children, highest child so far]
    while stack:
        frame = stack[-1]
        for c in frame[1]:
            if not isinstance(c, _PLAIN_TYPES):
                raise _Refused(f"it holds a {type(c).__name__}")
            if not isinstance(c, (list, tuple, dict)):
                continue
            if id(c) in on_path:
                raise _Refused("it holds itself")
            h = height.get(id(c))
            if h is None:
                if len(stack) >= MAX_PICKLE_DEPTH:
                    raise _Refused("it nests too deeply")
                on_path.add(id(c))
                stack.append([c, iter(_children(c)), 0])
                break
            if len(stack) + h > MAX_PICKLE_DEPTH:
                raise _Refused("it nests too deeply")
            frame[2] = max(frame[2], h)
        else:
            stack.pop()
            on_path.discard(id(frame[0]))
            height[id(frame[0])] = frame[2] + 1
            if stack:
                stack[-1][2] = max(stack[-1][2], frame[2] + 1)


def load_pickle_restricted(path) -> object:
    """Unpickle ``path`` allowing only str/list/tuple/dict/int/float/bool/None (nested); refuse anything else.

    Raises DataFormatError naming the file when it holds, or tries to build, any other object.
    """
    from lgdkit.jsonio import read_bytes

    path = Path(path)
    data = read_bytes(path, "pickle file", DataFormatError, limit=MAX_PICKLE_BYTES)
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
    """``np.load`` of a ``.npy`` file with pickles disallowed (an object array is refused), its declared size
    checked against the image pixel cap first."""
    from lgdkit.imageio import check_npy_header

    path = Path(path)
    try:
        check_npy_header(path, "array file")
    except InputError as err:
        raise DataFormatError(str(err)) from None
    try:
        return np.load(path, allow_pickle=False)
    except ValueError as err:
        raise DataFormatError(f"refused to load {path}: {err}.") from None
    except Exception as err:
        raise DataFormatError(f"{path} is not a readable .npy file ({type(err).__name__}).") from None
