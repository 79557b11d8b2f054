"""Reading images, depth maps, videos and cameras into lgdkit's conventions.

Every reader returns what docs/architecture.md promises: colour images are ``uint8 [H, W, 3]`` RGB, depth
maps are ``float32 [H, W]`` metres (0 or NaN = no reading). OpenCV decodes everything (it loads BGR; the
conversion happens here, once). What this module accepts and how it converts it:

- PNG, JPEG, BMP, TIFF, PPM/PGM, WebP: whatever OpenCV can decode. JPEG EXIF orientation is applied.
- grey (one channel) is replicated to three channels.
- RGBA / grey+alpha: the alpha channel is composited onto a **white** background (a transparent product photo
  then looks as it would on a web page, not black); fully opaque images are unchanged.
- 16-bit images are scaled linearly to 8-bit (``value / 257``, so 65535 -> 255); float images are taken as
  [0, 1] when their maximum is <= 1, else as [0, 255], and clipped.
- any size, as long as both sides are at least ``MIN_SIDE_PX`` pixels (the model letterboxes it) and the
  image has at most ``max_image_pixels()`` pixels (default ``DEFAULT_MAX_IMAGE_PIXELS``, 64 Mpx; set
  ``lgdkit.imageio.MAX_IMAGE_PIXELS`` or the environment variable ``LGDKIT_MAX_IMAGE_PIXELS``). The size is
  read from the file's header (PNG, JPEG, BMP, TIFF, PNM, WebP) before anything is decoded, so a small file
  that claims a huge picture costs nothing; other formats are held to OpenCV's own limit while decoding.
- only regular files are read (a FIFO or device as a "file" would block forever); a `.npy` depth map whose
  header declares more than 4 values per allowed pixel is refused before it is loaded.

Errors a user can cause (missing, empty, unreadable or too small files; a camera that does not open) raise
:class:`lgdkit.errors.InputError` or :class:`lgdkit.errors.BackendError` with one sentence.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from lgdkit.errors import BackendError, InputError

log = logging.getLogger(__name__)

# Smallest side an image may have: a 1x1 (or 1xN) image carries no object to grasp.
MIN_SIDE_PX = 2
DEFAULT_MAX_IMAGE_PIXELS = 64 * 2**20
"""Largest image read (width x height): 8192 x 8192; decoding it to RGB takes about 200 MB."""
MAX_IMAGE_PIXELS: int | None = None
"""Set to override the pixel cap for this process (else ``LGDKIT_MAX_IMAGE_PIXELS`` or the default)."""
MAX_IMAGE_FILE_BYTES_PER_PIXEL = 8
"""A file bigger than this many bytes per allowed pixel (16-bit RGBA, uncompressed) is refused unread."""
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".ppm", ".pgm", ".pnm", ".webp")
VIDEO_EXTENSIONS = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg")
# Codecs that OpenCV's bundled FFmpeg writes on these machines (H.264 / avc1 is not available).
VIDEO_CODECS = {".mp4": "mp4v", ".avi": "MJPG"}
# Depth stored as integers (16-bit PNG/TIFF, integer .npy) is in millimetres.
DEPTH_INT_SCALE_M = 1e-3


def max_image_pixels() -> int:
    """The pixel cap in force: ``MAX_IMAGE_PIXELS``, else ``LGDKIT_MAX_IMAGE_PIXELS``, else the default."""
    if MAX_IMAGE_PIXELS is not None:
        return int(MAX_IMAGE_PIXELS)
    env = os.environ.get("LGDKIT_MAX_IMAGE_PIXELS")
    if env is None or not env.strip():
        return DEFAULT_MAX_IMAGE_PIXELS
    try:
        value = int(float(env))
    except ValueError:
        value = 0
    if value < 1:
        raise InputError(f"LGDKIT_MAX_IMAGE_PIXELS must be a positive number of pixels, not {env!r}.")
    return value


def check_regular_file(p: Path, what: str) -> None:
    """InputError unless ``p`` is a regular file (or a link to one): missing, a folder, a FIFO, a device."""
    import stat

    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise InputError(f"{what} file not found: {p}") from None
    except OSError as err:
        raise InputError(f"cannot read {what} file {p}: {err.strerror or err}") from None
    if stat.S_ISDIR(mode):
        raise InputError(f"{what} path is a folder, not a file: {p}")
    if not stat.S_ISREG(mode):
        raise InputError(f"{what} path {p} is not a regular file (a pipe, socket or device); give an image file.")


def _read_bytes(path: str | os.PathLike, what: str) -> tuple[Path, np.ndarray]:
    p = Path(path)
    check_regular_file(p, what)
    cap = max_image_pixels()
    size = p.stat().st_size
    if size > MAX_IMAGE_FILE_BYTES_PER_PIXEL * cap:
        raise InputError(f"{what} file {p} is {size:,} bytes, more than any image of at most {cap:,} pixels "
                         "needs (LGDKIT_MAX_IMAGE_PIXELS sets the cap).")
    try:
        data = np.fromfile(p, dtype=np.uint8)
    except OSError as err:
        raise InputError(f"cannot read {what} file {p}: {err.strerror or err}") from None
    if data.size == 0:
        raise InputError(f"{what} file is empty (0 bytes): {p}")
    return p, data


def _be(b: bytes) -> int:
    return int.from_bytes(b, "big")


def _le(b: bytes) -> int:
    return int.from_bytes(b, "little")


_PNM_HEADER = re.compile(rb"P[1-6](?:\s|#[^\n]*\n)+(\d{1,12})(?:\s|#[^\n]*\n)+(\d{1,12})")
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def _jpeg_size(data: memoryview) -> tuple[int, int] | None:
    i, n = 2, len(data)
    while i + 9 <= n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, 0xD8) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        if marker in _JPEG_SOF:
            return _be(data[i + 7:i + 9]), _be(data[i + 5:i + 7])
        if marker in (0xD9, 0xDA):  # end of image / start of scan before any frame header
            return None
        i += 2 + _be(data[i + 2:i + 4])
    return None


def _tiff_size(data: memoryview) -> tuple[int, int] | None:
    order = "little" if data[:2] == b"II" else "big"

    def num(a: int, k: int) -> int:
        return int.from_bytes(data[a:a + k], order)

    ifd = num(4, 4)
    if ifd + 2 > len(data):
        return None
    found: dict[int, int] = {}
    for e in range(min(num(ifd, 2), (len(data) - ifd - 2) // 12)):
        a = ifd + 2 + 12 * e
        tag, kind = num(a, 2), num(a + 2, 2)
        if tag in (256, 257) and kind in (3, 4):
            found[tag] = num(a + 8, 2 if kind == 3 else 4)
    return (found[256], found[257]) if len(found) == 2 else None


def image_dimensions(data) -> tuple[int, int] | None:
    """(width, height) from an image file's header, without decoding it: PNG, JPEG, BMP, TIFF, PNM and WebP;
    None for another format or a header too short to say. Reads a few hundred bytes (a JPEG's segment
    headers up to its frame header); linear in the bytes it looks at."""
    d = memoryview(np.ascontiguousarray(data, dtype=np.uint8).reshape(-1)).cast("B")
    head = bytes(d[:32])
    try:
        if head.startswith(b"\x89PNG\r\n\x1a\n") and len(d) >= 24:
            return _be(d[16:20]), _be(d[20:24])
        if head.startswith(b"\xff\xd8"):
            return _jpeg_size(d)
        if head.startswith(b"BM") and len(d) >= 26:
            if _le(d[14:18]) == 12:
                return _le(d[18:20]), _le(d[20:22])
            return abs(int.from_bytes(d[18:22], "little", signed=True)), abs(
                int.from_bytes(d[22:26], "little", signed=True))
        if head[:4] in (b"II*\x00", b"MM\x00*") and len(d) >= 8:
            return _tiff_size(d)
        if head.startswith(b"RIFF") and head[8:12] == b"WEBP" and len(d) >= 30:
            chunk = head[12:16]
            if chunk == b"VP8X":
                return 1 + _le(d[24:27]), 1 + _le(d[27:30])
            if chunk == b"VP8 ":
                return _le(d[26:28]) & 0x3FFF, _le(d[28:30]) & 0x3FFF
            if chunk == b"VP8L":
                bits = _le(d[21:25])
                return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
            return None
        if head[:1] == b"P":
            m = _PNM_HEADER.match(bytes(d[:4096]))
            return (int(m[1]), int(m[2])) if m else None
    except (IndexError, ValueError):
        return None
    return None


def check_npy_header(p: Path, what: str) -> None:
    """Refuse a ``.npy`` whose header declares more than ``max_image_pixels()`` elements per channel (at most
    4 channels), before ``np.load`` allocates it: a 128-byte header can claim 37 GB."""
    try:
        with open(p, "rb") as f:
            fmt = np.lib.format
            read = fmt.read_array_header_1_0 if fmt.read_magic(f) == (1, 0) else fmt.read_array_header_2_0
            shape, _, _ = read(f)
    except (ValueError, OSError, SyntaxError, EOFError) as err:
        raise InputError(f"{p} is not a plain .npy array: {err}") from None
    n = int(np.prod(shape, dtype=object)) if shape else 1
    if n > 4 * max_image_pixels():
        raise InputError(f"{what} {p} declares an array of shape {tuple(shape)} ({n:,} values); the limit is "
                         f"{4 * max_image_pixels():,} (LGDKIT_MAX_IMAGE_PIXELS sets it).")


def _check_pixels(w: int, h: int, p: Path, what: str) -> None:
    cap = max_image_pixels()
    if w * h > cap:
        raise InputError(f"{what} {p} is {w}x{h} pixels ({w * h:,}); the limit is {cap:,} "
                         "(LGDKIT_MAX_IMAGE_PIXELS sets it).")


def _decode(p: Path, data: np.ndarray, flags: int, what: str) -> np.ndarray | None:
    """``cv2.imdecode`` behind the pixel cap: the header's size is checked first; OpenCV's own errors and
    allocation failures are an InputError naming the file."""
    dims = image_dimensions(data)
    if dims is not None:
        _check_pixels(dims[0], dims[1], p, what)
    try:
        with _quiet_opencv():  # a truncated TIFF makes libtiff log several lines; the InputError says it once
            img = cv2.imdecode(data, flags)
    except (cv2.error, MemoryError):
        raise InputError(f"{p} could not be decoded as an image (corrupt, or too large for OpenCV).") from None
    if img is not None:
        _check_pixels(img.shape[1], img.shape[0], p, what)
    return img


def decode_unchanged(path: str | os.PathLike, what: str = "image") -> np.ndarray | None:
    """An image file decoded as stored (``IMREAD_UNCHANGED``: bit depth and channels kept), behind the same
    checks as :func:`read_image` (regular file, pixel cap); None when OpenCV cannot decode it."""
    p, data = _read_bytes(path, what)
    return _decode(p, data, cv2.IMREAD_UNCHANGED, what)


def to_rgb8(img: np.ndarray, name: str = "image") -> np.ndarray:
    """Convert a decoded OpenCV array (BGR/BGRA/grey, 8/16-bit or float) to ``uint8 [H, W, 3]`` RGB."""
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (2, 3, 4)):
        raise InputError(f"{name} has an unsupported layout {img.shape} (expected grey, RGB or RGBA).")
    if img.dtype == np.uint8:
        f = None
    elif img.dtype == np.uint16:
        f = img.astype(np.float32) / 257.0
    elif np.issubdtype(img.dtype, np.floating):
        f = np.nan_to_num(img.astype(np.float32))
        if f.max(initial=0.0) <= 1.0:
            f = f * 255.0
    elif np.issubdtype(img.dtype, np.integer):
        f = img.astype(np.float32)
    else:
        raise InputError(f"{name} has an unsupported pixel type {img.dtype}.")
    if f is not None:
        img = np.clip(np.rint(f), 0, 255).astype(np.uint8)
    if img.ndim == 2:
        return np.ascontiguousarray(np.repeat(img[:, :, None], 3, axis=2))
    if img.shape[2] == 2:  # grey + alpha
        img = np.dstack([img[:, :, 0]] * 3 + [img[:, :, 1]])
    if img.shape[2] == 4:
        alpha = img[:, :, 3:4].astype(np.float32) / 255.0
        bgr = img[:, :, :3].astype(np.float32) * alpha + 255.0 * (1.0 - alpha)
        img = np.clip(np.rint(bgr), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(img[:, :, ::-1])


def _check_size(img: np.ndarray, name: str) -> None:
    h, w = img.shape[:2]
    if h < MIN_SIDE_PX or w < MIN_SIDE_PX:
        raise InputError(f"image {name} is {w}x{h} pixels; both sides must be at least {MIN_SIDE_PX}.")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as ``uint8 [H, W, 3]`` RGB (see the module docstring for the conversions).

    Raises InputError for a missing, empty, non-image or too-small file.
    """
    p, data = _read_bytes(path, "image")
    img = _decode(p, data, cv2.IMREAD_UNCHANGED, "image")
    if img is not None and data[:2].tobytes() == b"\xff\xd8" and img.dtype == np.uint8 and img.ndim == 3:
        # IMREAD_UNCHANGED ignores EXIF orientation; IMREAD_COLOR applies it (phone photos).
        oriented = _decode(p, data, cv2.IMREAD_COLOR, "image")
        img = img if oriented is None else oriented
    if img is None or img.size == 0:
        raise InputError(f"{p} is not an image OpenCV can decode (PNG, JPEG, BMP, TIFF, PPM, WebP).")
    _check_size(img, str(p))
    return to_rgb8(img, str(p))


def read_depth(path: str | os.PathLike) -> np.ndarray:
    """Read a depth map as ``float32 [H, W]`` metres; 0 or NaN means no reading.

    ``.npy``: float arrays are metres, integer arrays millimetres (loaded without pickle). 16-bit PNG/TIFF:
    millimetres. 32-bit float TIFF: metres.
    """
    p, data = _read_bytes(path, "depth")
    if p.suffix.lower() == ".npy":
        check_npy_header(p, "depth map")
        try:
            arr = np.load(p, allow_pickle=False)
        except (ValueError, OSError, MemoryError) as err:
            raise InputError(f"{p} is not a plain .npy array: {err}") from None
    else:
        arr = _decode(p, data, cv2.IMREAD_UNCHANGED, "depth map")
        if arr is None:
            raise InputError(f"{p} is not a depth image OpenCV can decode (16-bit PNG/TIFF in mm, or .npy).")
        if arr.dtype == np.uint8:
            raise InputError(f"{p} is an 8-bit image; depth must be 16-bit PNG/TIFF (mm), float TIFF or "
                             ".npy (m).")
    arr = np.squeeze(arr)
    if arr.ndim == 2:
        _check_pixels(arr.shape[1], arr.shape[0], p, "depth map")
    if arr.ndim != 2:
        raise InputError(f"depth map {p} has shape {arr.shape}; expected one channel [H, W].")
    if np.issubdtype(arr.dtype, np.integer):
        depth = arr.astype(np.float32) * DEPTH_INT_SCALE_M
    elif np.issubdtype(arr.dtype, np.floating):
        depth = arr.astype(np.float32)
    else:
        raise InputError(f"depth map {p} has an unsupported type {arr.dtype}.")
    _check_size(depth, str(p))
    return depth


def write_image(path: str | os.PathLike, image_rgb: np.ndarray) -> Path:
    """Write a ``uint8 [H, W, 3]`` RGB image; the format follows the extension (PNG, JPEG, BMP, TIFF)."""
    p = Path(path)
    if p.suffix.lower() not in IMAGE_EXTENSIONS:
        raise InputError(f"cannot write image {p}: use one of {', '.join(IMAGE_EXTENSIONS)}.")
    p.parent.mkdir(parents=True, exist_ok=True)
    ok, buf = cv2.imencode(p.suffix.lower(), np.ascontiguousarray(image_rgb[:, :, ::-1]))
    if not ok:
        raise InputError(f"cannot encode an image as {p.suffix} for {p}.")
    try:
        buf.tofile(p)
    except OSError as err:
        raise InputError(f"cannot write {p}: {err.strerror or err}") from None
    return p


class _NativeQuiet:
    """Silence OpenCV's and FFmpeg's own messages (e.g. "moov atom not found", libtiff errors) for a moment.

    Native code prints straight to file descriptor 2, so the descriptor itself points at /dev/null meanwhile,
    and OpenCV's log level is set to silent; the typed error then says what went wrong, once. Both are
    process-wide, so nested and concurrent users share one redirection (counted under a lock): the last one
    out restores them.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._depth = 0
        self._saved_fd: int | None = None
        self._saved_level = None

    def __enter__(self):
        with self._lock:
            if self._depth == 0:
                self._saved_level = cv2.utils.logging.getLogLevel()
                cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
                sys.stderr.flush()
                self._saved_fd = os.dup(2)
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, 2)
                os.close(devnull)
            self._depth += 1
        return self

    def __exit__(self, *exc):
        with self._lock:
            self._depth -= 1
            if self._depth == 0:
                os.dup2(self._saved_fd, 2)
                os.close(self._saved_fd)
                cv2.utils.logging.setLogLevel(self._saved_level)


_native_quiet = _NativeQuiet()


def _quiet_opencv() -> _NativeQuiet:
    return _native_quiet


def _fps_or_default(fps) -> float:
    """``fps`` as a float; 30 where it is missing or not positive (OpenCV reports 0 when it does not know)."""
    return float(fps) if fps and fps > 0 else 30.0


class _CaptureFrames:
    """What :class:`VideoReader` and :class:`Camera` share: ``read()`` / iteration over an OpenCV capture
    ``self._cap`` as ``uint8 [H, W, 3]`` RGB, ``close()`` and the context manager. Subclasses open ``_cap`` and
    name their source (for error messages) in ``_source_name``."""

    _cap: cv2.VideoCapture

    def _source_name(self) -> str:
        raise NotImplementedError

    def read(self) -> np.ndarray | None:
        """The next frame, or None at the end (of the file, or when the camera stops delivering)."""
        ok, frame = self._cap.read()
        return to_rgb8(frame, self._source_name()) if ok and frame is not None else None

    def __iter__(self) -> Iterator[np.ndarray]:
        while (frame := self.read()) is not None:
            yield frame

    def close(self) -> None:
        self._cap.release()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class VideoReader(_CaptureFrames):
    """Frames of a video file as ``uint8 [H, W, 3]`` RGB. Iterate it; use as a context manager."""

    def __init__(self, path: str | os.PathLike):
        p = Path(path)
        check_regular_file(p, "video")
        if p.stat().st_size == 0:
            raise InputError(f"video file is empty (0 bytes): {p}")
        self.path = p
        with _quiet_opencv():
            self._cap = cv2.VideoCapture(str(p))
            opened = self._cap.isOpened()
        if not opened:
            raise InputError(f"{p} is not a video OpenCV can decode.")
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = _fps_or_default(fps)
        self.frame_count = int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        self.size = (int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
                     int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT)))

    def _source_name(self) -> str:
        return str(self.path)


class VideoWriter:
    """Write ``uint8 [H, W, 3]`` RGB frames to ``.mp4`` (mp4v) or ``.avi`` (MJPG).

    The frame size is fixed by the first frame unless ``size=(width, height)`` is given; later frames of
    another size are resized to it. The codecs need even sides: an odd-sized frame gets one edge row/column
    replicated at the bottom/right (``size`` is the written size), so no pixel is lost.
    """

    def __init__(self, path: str | os.PathLike, fps: float, size: tuple[int, int] | None = None):
        self.path = Path(path)
        ext = self.path.suffix.lower()
        if ext not in VIDEO_CODECS:
            raise InputError(f"cannot write video {self.path}: use .mp4 (mp4v) or .avi (MJPG); H.264 is not "
                             "available in this OpenCV build.")
        self.fps = _fps_or_default(fps)
        self._frame_size = size
        self.size: tuple[int, int] | None = None
        self.frames_written = 0
        self._writer = None

    def _open(self, frame_size: tuple[int, int]) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._frame_size = frame_size
        self.size = (frame_size[0] + frame_size[0] % 2, frame_size[1] + frame_size[1] % 2)
        fourcc = cv2.VideoWriter_fourcc(*VIDEO_CODECS[self.path.suffix.lower()])
        self._writer = cv2.VideoWriter(str(self.path), fourcc, self.fps, self.size)
        if not self._writer.isOpened():
            raise InputError(f"cannot open {self.path} for writing video.")

    def write(self, frame_rgb: np.ndarray) -> None:
        if self._writer is None:
            self._open(self._frame_size or (frame_rgb.shape[1], frame_rgb.shape[0]))
        if (frame_rgb.shape[1], frame_rgb.shape[0]) != self._frame_size:
            frame_rgb = cv2.resize(frame_rgb, self._frame_size, interpolation=cv2.INTER_AREA)
        if self.size != self._frame_size:
            pad_x, pad_y = self.size[0] - self._frame_size[0], self.size[1] - self._frame_size[1]
            frame_rgb = cv2.copyMakeBorder(frame_rgb, 0, pad_y, 0, pad_x, cv2.BORDER_REPLICATE)
        self._writer.write(np.ascontiguousarray(frame_rgb[:, :, ::-1]))
        self.frames_written += 1

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _open_capture(index: int) -> cv2.VideoCapture:
    """The OpenCV capture for a camera index (a seam for tests, which replay a video file instead)."""
    return cv2.VideoCapture(index)


class Camera(_CaptureFrames):
    """An OpenCV camera: iterate it for ``uint8 [H, W, 3]`` RGB frames; use as a context manager."""

    def __init__(self, index: int, width: int | None = None, height: int | None = None):
        self.index = int(index)
        with _quiet_opencv():
            self._cap = _open_capture(self.index)
            opened = self._cap is not None and self._cap.isOpened()
        if not opened:
            raise BackendError(f"camera {self.index} does not open (no such device, or it is in use).")
        if width:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        if height:
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        fps = self._cap.get(cv2.CAP_PROP_FPS)
        self.fps = _fps_or_default(fps)

    def _source_name(self) -> str:
        return f"camera {self.index}"


def open_camera(index: int, width: int | None = None, height: int | None = None) -> Camera:
    """Open camera ``index``; raises BackendError with one sentence when it does not open."""
    return Camera(index, width, height)


def list_images(folder: str | os.PathLike) -> list[Path]:
    """Image files directly inside ``folder`` (by extension), sorted by name."""
    return sorted(p for p in Path(folder).iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTENSIONS)


class Source:
    """An image file, a folder of images, a video file or a camera; iterate for ``(name, frame_rgb)``.

    ``kind`` is "image", "folder", "video" or "camera"; ``is_stream`` is True for video and camera (frames
    of one scene in time order); ``fps`` is the stream's nominal rate (None for images).
    """

    def __init__(self, source: str | os.PathLike | None = None, camera: int | None = None):
        self.fps: float | None = None
        self.image: np.ndarray | None = None
        """The decoded picture when ``kind`` is "image" (read at once, so a bad file fails here)."""
        self._files: list[Path] = []
        self._stream = None
        if camera is not None:
            self.kind, self.name = "camera", f"camera:{int(camera)}"
            self._stream = open_camera(int(camera))
            self.fps = self._stream.fps
            return
        if source is None or str(source) == "":
            raise InputError("no SOURCE given: pass an image file, a folder, a video file or --camera INDEX.")
        p = Path(source)
        self.name = str(source)
        if not p.exists():
            raise InputError(f"source not found: {p}")
        if not p.is_dir():
            check_regular_file(p, "source")
        if p.is_dir():
            self.kind = "folder"
            self._files = list_images(p)
            if not self._files:
                raise InputError(f"folder {p} holds no images ({', '.join(IMAGE_EXTENSIONS)}).")
        elif p.suffix.lower() in VIDEO_EXTENSIONS:
            self.kind = "video"
            self._stream = VideoReader(p)
            self.fps = self._stream.fps
        else:
            self.kind = "image"
            self._files = [p]
            self.image = read_image(p)

    @property
    def is_stream(self) -> bool:
        return self.kind in ("video", "camera")

    def __iter__(self) -> Iterator[tuple[str, np.ndarray]]:
        if self.kind == "image":
            yield str(self._files[0]), self.image
            return
        if self._stream is None:
            for f in self._files:
                yield str(f), read_image(f)
            return
        for i, frame in enumerate(self._stream):
            yield f"{self.name}#{i}", frame

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def iter_source(source: str | os.PathLike | None = None, camera: int | None = None
                ) -> Iterator[tuple[str, np.ndarray]]:
    """Yield ``(name, frame_rgb)`` over an image file, a folder of images, a video file or a camera.

    Names are the file path for images, ``"<path>#<frame index>"`` for video frames and
    ``"camera:<index>#<frame index>"`` for camera frames.
    The source is opened (and checked; a single image decoded) at once, before the first frame is asked for.
    """
    src = Source(source, camera)

    def frames():
        with src:
            yield from src

    return frames()
