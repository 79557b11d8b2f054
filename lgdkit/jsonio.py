"""Bounded JSON reading: the one way lgdkit parses JSON that comes from a file.

``json.loads`` recurses once per nesting level, so a file of 100,000 ``[`` raises RecursionError, and a
merely deep one (a few hundred levels) makes every later walk over the data deep too. Every JSON file lgdkit
reads (a native dataset's info.json, scenes.jsonl and manifest.jsonl, a model's config.json, calibration and
board files, ``lgdkit detect --batch`` files, the metadata inside an export) goes through :func:`loads` or
:func:`read_json` here, which bound what a file can cost before the parser sees it:

- size: a document at most ``MAX_JSON_BYTES``, a JSON Lines file's line at most ``MAX_JSONL_LINE_BYTES``;
- nesting: at most ``MAX_JSON_DEPTH`` levels of arrays/objects, counted by one linear, non-recursive scan;
- only regular files are read (a FIFO or a device would block the reader forever).

A violation, or text that is not JSON, raises the caller's ``LgdkitError`` subclass with one sentence.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from lgdkit.errors import DataFormatError, InputError, LgdkitError

MAX_JSON_DEPTH = 64
"""Deepest nesting of arrays and objects accepted; lgdkit's own files nest at most 4 levels."""
MAX_JSON_BYTES = 64 * 2**20
"""Largest JSON document (info.json, config.json, a calibration file) read, in bytes."""
MAX_JSONL_LINE_BYTES = 16 * 2**20
"""Largest line of a JSON Lines file (a manifest or batch record) read, in bytes."""

# A JSON string (no raw newline inside: JSON forbids it, and JSON Lines relies on it). The two alternatives
# cannot both match a character, so the scan is linear.
_STRING = re.compile(rb'"(?:[^"\\\n]|\\.)*"')
_OPEN = np.zeros(256, np.int8)
_OPEN[[ord("["), ord("{")]] = 1
_OPEN[[ord("]"), ord("}")]] = -1
_CHUNK = 4 * 2**20


def max_depth(data: bytes) -> tuple[int, int]:
    """(deepest nesting of ``[``/``{`` outside strings in ``data``, the 1-based line where it is reached),
    each line counted on its own (a JSON Lines file is measured line by line).

    Linear time and memory, no recursion: strings are blanked by one regular-expression pass, then a
    cumulative sum over the bracket bytes gives the depth at every byte, in chunks that end at a newline.
    """
    worst, worst_line, line0, start = 0, 1, 1, 0
    while start < len(data):
        end = data.find(b"\n", min(start + _CHUNK, len(data)))
        end = len(data) if end < 0 else end + 1
        chunk = _STRING.sub(b'""', data[start:end])
        arr = np.frombuffer(chunk, np.uint8)
        depth = np.cumsum(_OPEN[arr], dtype=np.int32)
        newlines = np.flatnonzero(arr == ord("\n"))
        if newlines.size:  # subtract the depth reached at the end of the previous line
            base = np.zeros(arr.size, np.int32)
            base[newlines[newlines + 1 < arr.size] + 1] = np.diff(np.concatenate([[0], depth[newlines]]))[
                newlines + 1 < arr.size]
            depth = depth - np.cumsum(base, dtype=np.int32)
        k = int(depth.argmax()) if depth.size else 0
        if depth.size and depth[k] > worst:
            worst, worst_line = int(depth[k]), line0 + int(np.count_nonzero(arr[:k] == ord("\n")))
        line0 += newlines.size
        start = end
    return worst, worst_line


def _check_bounds(data: bytes, where: str, error: type[LgdkitError], line_limit: bool) -> None:
    if line_limit:
        longest = max((len(line) for line in data.split(b"\n")), default=0)
        if longest > MAX_JSONL_LINE_BYTES:
            raise error(f"{where} has a line of {longest:,} bytes; a line may hold at most "
                        f"{MAX_JSONL_LINE_BYTES:,}.")
    elif len(data) > MAX_JSON_BYTES:
        raise error(f"{where} is {len(data):,} bytes; a JSON file may hold at most {MAX_JSON_BYTES:,}.")
    depth, line = max_depth(data)
    if depth > MAX_JSON_DEPTH:
        at = f" on line {line}" if line_limit else ""
        raise error(f"{where} nests {depth} levels of arrays/objects{at}; at most {MAX_JSON_DEPTH} are allowed.")


def loads(text: str | bytes, where: str, error: type[LgdkitError] = DataFormatError):
    """Parse one JSON document; ``where`` names it in the one-sentence ``error`` raised when it is too big,
    too deep or not valid JSON."""
    data = text.encode("utf-8", "surrogatepass") if isinstance(text, str) else bytes(text)
    _check_bounds(data, where, error, line_limit=False)
    try:
        return json.loads(data)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError, ValueError) as err:
        why = err.msg if isinstance(err, json.JSONDecodeError) else type(err).__name__
        raise error(f"{where} is not valid JSON ({why}).") from None


def check_jsonl(data: bytes, where: str, error: type[LgdkitError] = DataFormatError) -> None:
    """Bound a whole JSON Lines buffer (line length, per-line nesting) before its lines are parsed."""
    _check_bounds(data, where, error, line_limit=True)


def read_bytes(path, what: str, error: type[LgdkitError] = InputError, limit: int | None = MAX_JSON_BYTES) -> bytes:
    """The bytes of a regular file (``what`` names it in errors); refuses FIFOs, devices and files over
    ``limit`` bytes before reading them."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise error(f"{what} {path} does not exist.") from None
    except OSError as err:
        raise error(f"cannot read {what} {path}: {err.strerror or err}.") from None
    import stat

    if not stat.S_ISREG(st.st_mode):
        kind = "a folder" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise error(f"{what} {path} is {kind}.")
    if limit is not None and st.st_size > limit:
        raise error(f"{what} {path} is {st.st_size:,} bytes; at most {limit:,} are read.")
    try:
        return path.read_bytes()
    except OSError as err:
        raise error(f"cannot read {what} {path}: {err.strerror or err}.") from None


def read_json(path, what: str, error: type[LgdkitError] = DataFormatError):
    """Read and parse the JSON document in ``path`` (a regular file of at most ``MAX_JSON_BYTES``)."""
    data = read_bytes(path, what, error)
    return loads(data, f"{what} {path}", error)
