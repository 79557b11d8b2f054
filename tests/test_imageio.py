import os
import struct

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lgdkit import imageio
from lgdkit.errors import BackendError, InputError
from lgdkit.imageio import (
    Source,
    VideoReader,
    VideoWriter,
    iter_source,
    open_camera,
    read_depth,
    read_image,
    write_image,
)


def rgb_pattern(h=37, w=53):
    """An image whose channels differ, so a BGR/RGB swap or a flip shows."""
    yy, xx = np.mgrid[0:h, 0:w]
    return np.dstack([xx * 4 % 256, yy * 6 % 256, np.full((h, w), 200)]).astype(np.uint8)


@pytest.mark.parametrize("ext", [".png", ".bmp", ".tiff", ".ppm"])
def test_lossless_formats_roundtrip_rgb(tmp_path, ext):
    img = rgb_pattern()
    path = tmp_path / f"a{ext}"
    assert cv2.imwrite(str(path), img[:, :, ::-1])
    out = read_image(path)
    assert out.dtype == np.uint8 and out.shape == (37, 53, 3)
    np.testing.assert_array_equal(out, img)


def test_jpeg_is_rgb(tmp_path):
    img = np.zeros((40, 60, 3), np.uint8)
    img[..., 0] = 220  # red
    cv2.imwrite(str(tmp_path / "r.jpg"), img[:, :, ::-1])
    out = read_image(tmp_path / "r.jpg")
    assert out.shape == (40, 60, 3)
    assert out[..., 0].mean() > 200 and out[..., 2].mean() < 20


def test_jpeg_exif_orientation_is_applied(tmp_path):
    # A phone photo stored landscape with "rotate 90 degrees clockwise" (orientation 6) in its EXIF block.
    bgr = np.zeros((20, 40, 3), np.uint8)
    bgr[:, :10] = (0, 0, 255)  # red band on the left
    jpeg = cv2.imencode(".jpg", bgr)[1].tobytes()
    tiff = b"II*\x00" + struct.pack("<IH", 8, 1) + struct.pack("<HHII", 0x0112, 3, 1, 6) + struct.pack("<I", 0)
    app1 = b"Exif\x00\x00" + tiff
    (tmp_path / "phone.jpg").write_bytes(jpeg[:2] + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + jpeg[2:])
    out = read_image(tmp_path / "phone.jpg")
    assert out.shape == (40, 20, 3)
    assert out[:5, :, 0].mean() > 200 and out[-5:, :, 0].mean() < 30  # the left band is now on top


def test_write_image(tmp_path):
    img = rgb_pattern()
    np.testing.assert_array_equal(read_image(write_image(tmp_path / "sub" / "w.png", img)), img)
    with pytest.raises(InputError, match="cannot write image"):
        write_image(tmp_path / "w.gif", img)


def test_grey_becomes_three_equal_channels(tmp_path):
    grey = (np.arange(30 * 20) % 256).astype(np.uint8).reshape(30, 20)
    cv2.imwrite(str(tmp_path / "g.png"), grey)
    cv2.imwrite(str(tmp_path / "g.pgm"), grey)
    for name in ("g.png", "g.pgm"):
        out = read_image(tmp_path / name)
        assert out.shape == (30, 20, 3)
        for c in range(3):
            np.testing.assert_array_equal(out[..., c], grey)


def test_rgba_is_composited_on_white(tmp_path):
    bgra = np.zeros((10, 12, 4), np.uint8)
    bgra[..., 2] = 255  # red in BGR order
    bgra[:, :6, 3] = 255  # left half opaque
    bgra[:, 6:, 3] = 0  # right half transparent
    bgra[0, 0, 3] = 128
    cv2.imwrite(str(tmp_path / "a.png"), bgra)
    out = read_image(tmp_path / "a.png")
    np.testing.assert_array_equal(out[1, 1], [255, 0, 0])
    np.testing.assert_array_equal(out[1, 10], [255, 255, 255])
    assert abs(int(out[0, 0, 1]) - 127) <= 1  # half-way to white


def test_16bit_is_scaled_to_8bit(tmp_path):
    img16 = np.zeros((8, 9, 3), np.uint16)
    img16[..., 0] = 65535
    img16[..., 1] = 257 * 100
    cv2.imwrite(str(tmp_path / "d.png"), img16)
    cv2.imwrite(str(tmp_path / "d.tiff"), img16[..., 0])
    out = read_image(tmp_path / "d.png")
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out[0, 0], [0, 100, 255])  # BGR file -> RGB
    assert (read_image(tmp_path / "d.tiff") == 255).all()


def test_large_and_odd_sizes(tmp_path):
    for h, w in [(2, 2), (3, 1999), (1200, 1601)]:
        cv2.imwrite(str(tmp_path / "s.png"), np.full((h, w, 3), 9, np.uint8))
        assert read_image(tmp_path / "s.png").shape == (h, w, 3)


def test_bad_files_are_clear_input_errors(tmp_path):
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "notes.png").write_text("this is not an image\n")
    cv2.imwrite(str(tmp_path / "one.png"), np.zeros((1, 1, 3), np.uint8))
    cases = {
        tmp_path / "missing.png": "not found",
        tmp_path / "empty.png": "empty",
        tmp_path / "notes.png": "not an image",
        tmp_path / "one.png": "1x1",
        tmp_path: "folder",
    }
    for path, words in cases.items():
        with pytest.raises(InputError, match=words) as exc:
            read_image(path)
        assert "\n" not in str(exc.value)


def test_read_depth(tmp_path):
    mm = np.array([[0, 500], [1000, 2345]], np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), mm)
    np.testing.assert_allclose(read_depth(tmp_path / "d.png"), [[0, 0.5], [1.0, 2.345]], rtol=1e-6)
    metres = np.array([[0.25, np.nan], [1.5, 0.0]], np.float32)
    np.save(tmp_path / "d.npy", metres)
    d = read_depth(tmp_path / "d.npy")
    assert d.dtype == np.float32 and d.shape == (2, 2)
    np.testing.assert_array_equal(d, metres)
    cv2.imwrite(str(tmp_path / "d8.png"), np.zeros((4, 4), np.uint8))
    with pytest.raises(InputError, match="8-bit"):
        read_depth(tmp_path / "d8.png")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object))
    with pytest.raises(InputError, match="npy"):
        read_depth(tmp_path / "obj.npy")
    with pytest.raises(InputError, match="not found"):
        read_depth(tmp_path / "none.npy")


@pytest.mark.parametrize("ext", [".mp4", ".avi"])
def test_video_roundtrip(tmp_path, ext):
    path = tmp_path / f"v{ext}"
    frames = []
    with VideoWriter(path, fps=12) as vw:
        for i in range(6):
            f = np.zeros((48, 64, 3), np.uint8)
            f[:, i * 8:(i + 1) * 8, 0] = 255  # a red bar moving right
            frames.append(f)
            vw.write(f)
    assert vw.frames_written == 6
    with VideoReader(path) as vr:
        got = list(vr)
        assert vr.fps == pytest.approx(12) and vr.size == (64, 48)
    assert len(got) == 6
    for i, f in enumerate(got):
        col = f[:, :, 0].mean(axis=0)
        assert abs(int(np.argmax(col)) // 8 - i) == 0
        assert f[..., 0].max() > 200 and f[..., 2].max() < 80  # red stays red (RGB order)


def test_video_writer_rejects_h264_extension(tmp_path):
    with pytest.raises(InputError, match="mp4"):
        VideoWriter(tmp_path / "v.mkv", fps=10)


def test_camera_that_does_not_open():
    with pytest.raises(BackendError, match="camera 97 does not open"):
        open_camera(97)


def test_iter_source_kinds(tmp_path, monkeypatch):
    img = rgb_pattern()
    folder = tmp_path / "imgs"
    folder.mkdir()
    cv2.imwrite(str(folder / "b.png"), img[:, :, ::-1])
    cv2.imwrite(str(folder / "a.jpg"), img[:, :, ::-1])
    (folder / "readme.txt").write_text("skip me")
    names = [n for n, _ in iter_source(folder)]
    assert [n.split("/")[-1] for n in names] == ["a.jpg", "b.png"]
    (name, frame), = list(iter_source(folder / "b.png"))
    assert name.endswith("b.png")
    np.testing.assert_array_equal(frame, img)

    video = tmp_path / "v.avi"
    with VideoWriter(video, fps=10) as vw:
        for _ in range(3):
            vw.write(img)
    src = Source(video)
    assert src.kind == "video" and src.is_stream and src.fps == pytest.approx(10)
    assert [n for n, _ in src] == [f"{video}#0", f"{video}#1", f"{video}#2"]

    # A camera is any capture OpenCV opens; replay the video through the camera path.
    monkeypatch.setattr(imageio, "_open_capture", lambda index: cv2.VideoCapture(str(video)))
    frames = list(iter_source(camera=0))
    # The codec wants even sides: the odd 53x37 frames were padded by one replicated column and row.
    assert vw.size == (54, 38)
    assert len(frames) == 3 and frames[0][0] == "camera:0#0" and frames[0][1].shape == (38, 54, 3)

    with pytest.raises(InputError, match="not found"):
        iter_source(tmp_path / "nope.png")  # checked at once, not at the first frame
    empty = tmp_path / "empty_dir"
    empty.mkdir()
    with pytest.raises(InputError, match="holds no images"):
        iter_source(empty)
    with pytest.raises(InputError, match="no SOURCE"):
        iter_source(None)


def test_native_log_silencing_restores_stderr_under_threads(tmp_path, capfd):
    from concurrent.futures import ThreadPoolExecutor

    good = tmp_path / "g.png"
    cv2.imwrite(str(good), rgb_pattern())
    tiff = cv2.imencode(".tiff", np.full((40, 40, 3), 7, np.uint8))[1].tobytes()
    (tmp_path / "cut.tiff").write_bytes(tiff[: len(tiff) // 2])
    level = cv2.utils.logging.getLogLevel()

    def read(path):
        try:
            return read_image(path).shape
        except InputError:
            return None

    with ThreadPoolExecutor(4) as pool:
        shapes = list(pool.map(read, [good, tmp_path / "cut.tiff"] * 20))
    assert shapes == [(37, 53, 3), None] * 20
    assert cv2.utils.logging.getLogLevel() == level
    os.write(2, b"still here\n")  # file descriptor 2 points at stderr again
    assert capfd.readouterr().err == "still here\n"


# ------------------------------------------------------------------------------ the pixel cap, from the header
def png_bytes(w: int, h: int, bit_depth: int = 8, colour: int = 2, idat: bytes = b"") -> bytes:
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, bit_depth, colour, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def test_a_png_claiming_50000_squared_is_one_line(tmp_path):
    (tmp_path / "huge.png").write_bytes(png_bytes(50000, 50000))
    with pytest.raises(InputError, match=r"50000x50000 pixels .* the limit is 67,108,864"):
        read_image(tmp_path / "huge.png")


def test_a_small_1bit_png_of_30000_squared_is_refused_before_decoding(tmp_path):
    import tracemalloc
    import zlib

    comp = zlib.compressobj(9)
    row = b"\x00" * (1 + 30000 // 8)
    idat = b"".join(comp.compress(row) for _ in range(30000)) + comp.flush()
    path = tmp_path / "bomb.png"
    path.write_bytes(png_bytes(30000, 30000, bit_depth=1, colour=0, idat=idat))
    assert path.stat().st_size < 200_000
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match="30000x30000"):
            read_image(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10 * 2**20  # nothing decoded (it was 13.8 GB)


def test_the_pixel_cap_is_settable(tmp_path, monkeypatch):
    img = rgb_pattern(40, 50)
    cv2.imwrite(str(tmp_path / "a.png"), img)
    monkeypatch.setenv("LGDKIT_MAX_IMAGE_PIXELS", "1000")
    with pytest.raises(InputError, match="50x40 pixels .* limit is 1,000"):
        read_image(tmp_path / "a.png")
    monkeypatch.setattr(imageio, "MAX_IMAGE_PIXELS", 2000)
    assert read_image(tmp_path / "a.png").shape == (40, 50, 3)
    monkeypatch.setattr(imageio, "MAX_IMAGE_PIXELS", None)
    monkeypatch.setenv("LGDKIT_MAX_IMAGE_PIXELS", "lots")
    with pytest.raises(InputError, match="LGDKIT_MAX_IMAGE_PIXELS must be"):
        read_image(tmp_path / "a.png")


@settings(max_examples=60, deadline=None)
@given(w=st.integers(2, 300), h=st.integers(2, 300), ext=st.sampled_from([".png", ".jpg", ".bmp", ".tif", ".ppm",
                                                                          ".pgm", ".webp"]))
def test_header_dimensions_match_what_opencv_decodes(w, h, ext):
    img = np.zeros((h, w, 3), np.uint8) if ext != ".pgm" else np.zeros((h, w), np.uint8)
    ok, buf = cv2.imencode(ext, img)
    assert ok
    assert imageio.image_dimensions(buf) == (w, h)
    dec = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    assert dec.shape[:2] == (h, w)


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=64), st.sampled_from([b"", b"\x89PNG\r\n\x1a\n", b"\xff\xd8", b"BM", b"II*\x00",
                                                 b"MM\x00*", b"RIFF\x00\x00\x00\x00WEBPVP8X", b"P6"]))
def test_header_parsing_never_raises_on_garbage(data, magic):
    dims = imageio.image_dimensions(np.frombuffer(magic + data, np.uint8))
    assert dims is None or (len(dims) == 2 and all(isinstance(v, int) and v >= 0 for v in dims))


def test_a_fifo_source_is_refused_instead_of_blocking(tmp_path, deadline):
    fifo = tmp_path / "camera.png"
    os.mkfifo(fifo)
    for call in (lambda: read_image(fifo), lambda: Source(fifo), lambda: read_depth(fifo),
                 lambda: VideoReader(tmp_path / "camera.png")):
        with deadline(5), pytest.raises(InputError, match="not a regular file"):
            call()


def test_a_npy_header_claiming_37_gb_is_refused_before_loading(tmp_path):
    from lgdkit.data.safe_load import load_npy
    from lgdkit.errors import DataFormatError

    head = "{'descr': '<f4', 'fortran_order': False, 'shape': (100000, 100000), }"
    head += " " * (118 - len(head)) + "\n"
    path = tmp_path / "depth.npy"
    path.write_bytes(b"\x93NUMPY\x01\x00" + len(head).to_bytes(2, "little") + head.encode() + b"\x00" * 64)
    with pytest.raises(InputError, match=r"shape \(100000, 100000\)"):
        read_depth(path)
    with pytest.raises(DataFormatError, match=r"shape \(100000, 100000\)"):
        load_npy(path)
    np.save(tmp_path / "ok.npy", np.ones((5, 6), np.float32))
    assert read_depth(tmp_path / "ok.npy").shape == (5, 6) and load_npy(tmp_path / "ok.npy").shape == (5, 6)
