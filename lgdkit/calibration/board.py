"""ChArUco calibration boards: a spec (dataclass, saved as JSON beside the printable PNG) and its OpenCV board.

Board frame (OpenCV's): origin at the outer corner of the top-left square, x along the columns (right on the
printed image), y along the rows (down on the printed image), z into the board, so a camera looking at the
printed side sees the board with z pointing away from it. Lengths are metres.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from lgdkit.errors import CalibrationError, InputError
from lgdkit.jsonio import read_json

BOARD_SPEC_KIND = "lgdkit-charuco-board"


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board. Defaults: 7 x 5 squares of 40 mm with 30 mm markers, a 280 x 200 mm pattern."""

    squares_x: int = 7
    """Number of squares along the board's x axis (columns)."""
    squares_y: int = 5
    """Number of squares along the board's y axis (rows)."""
    square_m: float = 0.040
    """Side of one chessboard square, metres (measure the print and correct this if the printer scaled it)."""
    marker_m: float = 0.030
    """Side of one ArUco marker inside a white square, metres; must be smaller than ``square_m``."""
    dictionary: str = "DICT_5X5_100"
    """Name of the OpenCV predefined ArUco dictionary (``cv2.aruco.<name>``)."""
    margin_m: float = 0.010
    """White border around the pattern on the printed image, metres (not part of the board geometry)."""

    def __post_init__(self) -> None:
        if self.squares_x < 2 or self.squares_y < 2:
            raise InputError(f"A ChArUco board needs at least 2 x 2 squares, got {self.squares_x} x {self.squares_y}.")
        if not (0 < self.marker_m < self.square_m):
            raise InputError(f"The marker side ({self.marker_m * 1e3:g} mm) must be positive and smaller than the "
                             f"square side ({self.square_m * 1e3:g} mm).")
        if not hasattr(cv2.aruco, self.dictionary):
            raise InputError(f"Unknown ArUco dictionary '{self.dictionary}' (e.g. DICT_5X5_100, DICT_4X4_50).")
        n_markers = (self.squares_x * self.squares_y) // 2
        dict_size = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary)).bytesList.shape[0]
        if n_markers > dict_size:
            raise InputError(f"The board needs {n_markers} markers but {self.dictionary} has only {dict_size}.")

    @property
    def size_m(self) -> tuple[float, float]:
        """Pattern size (width along x, height along y) in metres, without the margin."""
        return self.squares_x * self.square_m, self.squares_y * self.square_m

    @property
    def n_corners(self) -> int:
        """Number of inner ChArUco corners (the points detection returns)."""
        return (self.squares_x - 1) * (self.squares_y - 1)

    def to_dict(self) -> dict:
        return {"kind": BOARD_SPEC_KIND, **dataclasses.asdict(self)}

    @classmethod
    def from_dict(cls, d: dict, source: str = "board spec") -> BoardSpec:
        if not isinstance(d, dict) or d.get("kind", BOARD_SPEC_KIND) != BOARD_SPEC_KIND:
            raise CalibrationError(f"{source} is not an lgdkit ChArUco board spec.")
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - fields - {"kind"}
        if unknown:
            raise CalibrationError(f"{source} has unknown board fields: {', '.join(sorted(unknown))}.")
        try:
            return cls(**{k: v for k, v in d.items() if k in fields})
        except TypeError as err:
            raise CalibrationError(f"{source} has a malformed board spec ({err}).") from None


def parse_squares(text: str) -> tuple[int, int]:
    """``"7x5"`` -> ``(7, 5)`` (columns x rows)."""
    try:
        cols, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--squares must look like 7x5 (columns x rows), got '{text}'.") from None
    return cols, rows


def make_board(spec: BoardSpec) -> cv2.aruco.CharucoBoard:
    """The OpenCV board object for ``spec``."""
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    return cv2.aruco.CharucoBoard((spec.squares_x, spec.squares_y), spec.square_m, spec.marker_m, dictionary)


def board_corners_m(spec: BoardSpec) -> np.ndarray:
    """``float64 [n_corners, 3]``: the inner corners in the board frame (metres), indexed by ChArUco id."""
    return np.asarray(make_board(spec).getChessboardCorners(), dtype=np.float64).reshape(-1, 3)


def make_board_image(spec: BoardSpec, px_per_mm: float = 10.0) -> np.ndarray:
    """A printable image of the board with its white margin: ``uint8 [H, W]`` grayscale.

    The pattern is exactly ``spec.size_m`` at ``px_per_mm`` (print at 100 % scale: 10 px/mm = 254 dpi); the
    margin adds ``spec.margin_m`` on each side. Pattern pixel (u, v) maps to board (x, y) = (u, v) / px_per_m.
    """
    if px_per_mm <= 0:
        raise InputError(f"px_per_mm must be positive, got {px_per_mm}.")
    px_per_m = px_per_mm * 1000.0
    w_m, h_m = spec.size_m
    pattern_wh = (int(round(w_m * px_per_m)), int(round(h_m * px_per_m)))
    pattern = make_board(spec).generateImage(pattern_wh, marginSize=0, borderBits=1)
    margin_px = int(round(spec.margin_m * px_per_m))
    return cv2.copyMakeBorder(pattern, margin_px, margin_px, margin_px, margin_px, cv2.BORDER_CONSTANT, value=255)


PAPER_MM = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
"""Paper sizes (width x height, portrait, mm) that ``--paper`` lays the board out on."""


def fit_to_paper(spec: BoardSpec, paper: str) -> tuple[float, bool]:
    """``(largest square side in mm, landscape)`` at which ``spec``'s pattern and margin fit on ``paper``,
    whichever orientation allows the larger square (in whole 0.5 mm steps)."""
    if paper not in PAPER_MM:
        raise InputError(f"--paper must be one of {', '.join(PAPER_MM)}, got '{paper}'.")
    short, long = PAPER_MM[paper]
    margin_mm = 2 * spec.margin_m * 1e3
    best = []
    for landscape, (w, h) in ((False, (short, long)), (True, (long, short))):
        side = min((w - margin_mm) / spec.squares_x, (h - margin_mm) / spec.squares_y)
        best.append((np.floor(side * 2) / 2, landscape))
    return max(best)


def place_on_paper(image: np.ndarray, paper: str, landscape: bool, px_per_mm: float) -> np.ndarray:
    """The board ``image`` centred on a white page of ``paper`` (the page is the whole PNG, so a print dialog's
    "actual size" puts the board where it is drawn)."""
    w_mm, h_mm = PAPER_MM[paper][::-1] if landscape else PAPER_MM[paper]
    W, H = int(round(w_mm * px_per_mm)), int(round(h_mm * px_per_mm))
    h, w = image.shape
    if h > H or w > W:
        raise InputError(f"The board ({w / px_per_mm:.0f} x {h / px_per_mm:.0f} mm with its margin) does not fit on "
                         f"{paper} ({w_mm:g} x {h_mm:g} mm); use a smaller --square-mm.")
    page = np.full((H, W), 255, np.uint8)
    y0, x0 = (H - h) // 2, (W - w) // 2
    page[y0:y0 + h, x0:x0 + w] = image
    return page


def png_with_dpi(image: np.ndarray, px_per_mm: float) -> bytes:
    """PNG bytes of ``image`` with a pHYs chunk (pixels per metre), so viewers and printers know its DPI."""
    import struct
    import zlib

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise InputError("Could not encode the board image as PNG.")
    data = buf.tobytes()
    ppm = int(round(px_per_mm * 1000))
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)  # unit 1: metre
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    ihdr_end = 8 + 8 + 13 + 4  # signature, IHDR length + type, IHDR data, CRC
    return data[:ihdr_end] + chunk + data[ihdr_end:]


def save_board(out_png: str | Path, spec: BoardSpec, px_per_mm: float = 10.0, paper: str | None = None,
               landscape: bool = False) -> tuple[Path, Path]:
    """Write the printable PNG (with its DPI; on a whole ``paper`` page when given) and its spec (same name,
    ``.json``). Returns both paths."""
    out_png = Path(out_png)
    if out_png.suffix.lower() != ".png":
        raise InputError(f"The board image must be a .png file, got '{out_png}'.")
    out_png.parent.mkdir(parents=True, exist_ok=True)
    image = make_board_image(spec, px_per_mm)
    if paper is not None:
        image = place_on_paper(image, paper, landscape, px_per_mm)
    try:
        out_png.write_bytes(png_with_dpi(image, px_per_mm))
    except OSError as err:
        raise InputError(f"Could not write the board image to '{out_png}' ({err.strerror}).") from None
    spec_path = out_png.with_suffix(".json")
    spec_path.write_text(json.dumps({**spec.to_dict(), "px_per_mm": px_per_mm}, indent=2) + "\n")
    return out_png, spec_path


def load_board_spec(path: str | Path) -> BoardSpec:
    """Read a board spec JSON written by :func:`save_board` (or the ``board`` entry of a calibration file)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"Board spec '{path}' does not exist (write one with 'lgdkit calibrate board').")
    d = read_json(path, "Board spec", CalibrationError)
    if isinstance(d, dict):
        d = {k: v for k, v in d.items() if k != "px_per_mm"}
    return BoardSpec.from_dict(d, source=f"'{path}'")
