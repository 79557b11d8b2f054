"""Build an asset library (``lgdkit.scene.assets``) from packaged or fetched mesh collections.

Sources (each read from a local folder; nothing is downloaded here, ``scripts/get_assets.sh`` fetches them):

- ``sweethome3d``: Debian's ``sweethome3d-furniture`` package (its ``.sh3f`` catalogues, zip files of OBJ +
  MTL + textures with a properties index giving each model's name, size in cm and rotation). CC0 and
  CC-BY 3.0 models; the household items of at most ``MAX_SIZE_M`` in ``SH3D_ITEMS`` are imported.
- ``ycb``: the YCB objects of the GitHub repository eleramp/pybullet-object-models (LGPL-2.1 repository;
  the YCB meshes themselves are CC-BY 4.0), OBJ in metres with V-HACD collision meshes. Where a texture
  image is absent from the snapshot, the object gets its real flat colour from ``YCB_ITEMS``.

Appearance is kept as colour: a model with one textured material keeps its texture and UVs; any other
model gets a small atlas of flat colours, one cell per material (its diffuse colour, times the mean of its
texture if it has one), so the whole object is one texture, as pybullet's renderers need.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import zipfile
from pathlib import Path

import numpy as np

from lgdkit.errors import DataFormatError, InputError
from lgdkit.scene.assets import ASSETS_FORMAT, INDEX_FILE

log = logging.getLogger(__name__)

MAX_SIZE_M = 0.27
# Density for objects whose source gives no mass (kg / m^3 of the bounding box, a light household item).
BOX_DENSITY = 250.0
ATLAS_CELL_PX = 16
TEXTURE_MAX_PX = 512
SURFACE_PX = 256
# Texture files of the Sweet Home 3D models whose names say they are a surface (tables, floors, walls).
SURFACE_WORDS = ("wood", "marble", "fabric", "floor", "tile", "stone", "leather", "carpet", "granit", "oak",
                 "pine", "walnut", "linen", "concrete", "brick", "parquet", "alder", "cherry", "beech", "slate")

# Sweet Home 3D item name -> (category, noun). Category keys the procedural library has keep its noun/split.
SH3D_ITEMS = {
    "Butter": ("butter", "butter"), "Coffee cup": ("cup", "cup"), "Plastic cup": ("cup", "cup"),
    "Cup": ("cup", "cup"), "Glass": ("glass", "glass"), "Beer glass": ("glass", "glass"),
    "Cocktail glass": ("wine_glass", "wine glass"), "Coffee mug": ("mug", "mug"), "Scissors": ("scissors", "scissors"),
    "Comb": ("comb", "comb"), "Cosmetics pot": ("jar", "jar"), "Baby bottle": ("baby_bottle", "baby bottle"),
    "Milk": ("milk_carton", "milk carton"), "Text marker": ("marker", "marker"),
    "Yogurt bottle": ("bottle", "bottle"), "Flacon": ("perfume", "perfume bottle"),
    "Headphones": ("headphones", "headphones"), "Apple iPhone": ("phone", "phone"), "Mobile phone": ("phone", "phone"),
    "Wireless phone": ("phone", "phone"), "Phone": ("phone", "phone"), "Basketball": ("ball", "ball"),
    "Soccer ball": ("ball", "ball"), "Bread": ("bread", "bread"), "Cactus": ("plant", "potted plant"),
    "Succulent plant": ("plant", "potted plant"), "Cup cake": ("cupcake", "cupcake"), "Hot dog": ("hot_dog", "hot dog"),
    "Wood toy": ("toy", "wooden toy"), "Biplane": ("toy_plane", "toy plane"), "Car model": ("toy_car", "toy car"),
    "Beer bottle": ("bottle", "bottle"), "Wine bottle": ("bottle", "bottle"), "Bottle": ("bottle", "bottle"),
    "Medicine bottle": ("pill_bottle", "pill bottle"), "Clock": ("clock", "alarm clock"), "Fork": ("fork", "fork"),
    "Kitchen knife": ("knife", "knife"), "Knife": ("knife", "knife"), "Lip stick": ("lipstick", "lipstick"),
    "Spoon": ("spoon", "spoon"), "Rubik's cube": ("puzzle_cube", "puzzle cube"),
    "Coffee press": ("coffee_press", "coffee press"), "Espresso kettle": ("kettle", "espresso pot"),
    "Hamburger": ("hamburger", "hamburger"), "Sunglasses": ("glasses", "glasses"), "Glasses": ("glasses", "glasses"),
    "Table tennis bat": ("paddle", "ping-pong paddle"), "Salt shaker": ("salt_shaker", "salt shaker"),
    "Spray bottle": ("spray_bottle", "spray bottle"), "Ashtray": ("ashtray", "ashtray"),
    "Hashtray": ("ashtray", "ashtray"),
    "Oval plate": ("plate", "plate"), "Plate": ("plate", "plate"), "Flashlight": ("flashlight", "flashlight"),
    "Tape measure": ("tape_measure", "tape measure"), "Stapler": ("stapler", "stapler"), "Pottery": ("pot", "pot"),
    "Pencil": ("pencil", "pencil"), "Candle": ("candle", "candle"), "Brush": ("hairbrush", "hairbrush"),
    "Sponge": ("sponge", "sponge"), "Soap": ("soap_bottle", "soap bottle"), "Creamer": ("jug", "jug"),
    "Medicine box": ("box", "box"), "Penbox": ("pen_holder", "pen holder"), "Sugar": ("box", "box"),
    "Teapot": ("teapot", "teapot"), "Camera": ("camera", "camera"), "Reflex camera": ("camera", "camera"),
    "Squeezer": ("juicer", "lemon squeezer"), "Tablet": ("tablet", "tablet"), "Watch": ("watch", "watch"),
    "Tape": ("tape_dispenser", "tape dispenser"), "Drill": ("drill", "power drill"),
    "Screwdriver": ("screwdriver", "screwdriver"), "Keys": ("keys", "keys"),
    "TV remote control": ("remote", "remote control"), "Joystick": ("gamepad", "game controller"),
    "French fries": ("fries", "french fries"), "Doll": ("doll", "doll"), "Book": ("book", "book"),
    "Handbag": ("handbag", "handbag"), "Thermometer": ("thermometer", "thermometer"),
    "Electronic scale": ("scale", "kitchen scale"), "Deer": ("toy_deer", "toy deer"),
}

# YCB folder -> (category, noun, mass kg, flat colour RGB 0..1 used where the texture image is absent).
YCB_ITEMS = {
    "YcbBanana": ("banana", "banana", 0.066, (0.93, 0.80, 0.20)),
    "YcbChipsCan": ("can", "can", 0.205, (0.75, 0.15, 0.12)),
    "YcbCrackerBox": ("box", "box", 0.411, (0.80, 0.15, 0.10)),
    "YcbFoamBrick": ("brick", "foam brick", 0.028, (0.80, 0.20, 0.15)),
    "YcbGelatinBox": ("box", "box", 0.097, (0.80, 0.15, 0.15)),
    "YcbHammer": ("hammer", "hammer", 0.665, (0.45, 0.35, 0.25)),
    "YcbMasterChefCan": ("can", "can", 0.414, (0.15, 0.30, 0.65)),
    "YcbMediumClamp": ("clamp", "clamp", 0.059, (0.90, 0.55, 0.10)),
    "YcbMustardBottle": ("bottle", "bottle", 0.603, (0.95, 0.80, 0.10)),
    "YcbPear": ("pear", "pear", 0.049, (0.65, 0.75, 0.20)),
    "YcbPottedMeatCan": ("can", "can", 0.370, (0.20, 0.35, 0.70)),
    "YcbPowerDrill": ("drill", "power drill", 0.895, (0.10, 0.45, 0.65)),
    "YcbScissors": ("scissors", "scissors", 0.082, (0.15, 0.35, 0.75)),
    "YcbStrawberry": ("strawberry", "strawberry", 0.018, (0.80, 0.10, 0.10)),
    "YcbTennisBall": ("ball", "ball", 0.058, (0.80, 0.90, 0.20)),
    "YcbTomatoSoupCan": ("can", "can", 0.349, (0.80, 0.15, 0.12)),
}

# The split of each category the procedural library does not have: about 30 % unseen, chosen to mix
# categories that look like ImageNet classes and ones that do not.
NEW_CATEGORIES = {
    "wine_glass", "comb", "headphones", "cupcake", "toy_plane", "pill_bottle", "lipstick", "coffee_press",
    "hamburger", "salt_shaker", "stapler", "hairbrush", "camera", "tape_dispenser", "remote", "doll",
    "strawberry", "clamp", "watch", "plate", "candle", "thermometer",
}


class ObjMesh:
    """A triangulated OBJ: ``v`` [N, 3], ``vt`` [M, 2], triangles of (v, vt) index corners, a material per
    triangle, and the materials' diffuse colour and texture path (from the MTL)."""

    def __init__(self, path: Path):
        path = Path(path)
        v, vt, tris, tri_uv, tri_mat = [], [], [], [], []
        mats: dict[str, dict] = {}
        current = ""
        try:
            lines = path.read_text(errors="replace").splitlines()
        except OSError as e:
            raise DataFormatError(f"cannot read mesh {path} ({e}).") from None
        for line in lines:
            parts = line.split()
            if not parts:
                continue
            tag = parts[0]
            if tag == "v":
                v.append([float(x) for x in parts[1:4]])
            elif tag == "vt":
                vt.append([float(x) for x in (parts[1:3] + ["0"])[:2]])
            elif tag == "usemtl":
                current = parts[1] if len(parts) > 1 else ""
            elif tag == "mtllib":
                mats.update(_read_mtl(path.parent / " ".join(parts[1:])))
            elif tag == "f":
                corners = []
                for c in parts[1:]:
                    idx = c.split("/")
                    vi = int(idx[0])
                    ti = int(idx[1]) if len(idx) > 1 and idx[1] else 0
                    corners.append((vi - 1 if vi > 0 else len(v) + vi,
                                    (ti - 1 if ti > 0 else len(vt) + ti) if ti else -1))
                for k in range(1, len(corners) - 1):
                    tri = (corners[0], corners[k], corners[k + 1])
                    tris.append([c[0] for c in tri])
                    tri_uv.append([c[1] for c in tri])
                    tri_mat.append(current)
        if not tris:
            raise DataFormatError(f"mesh {path} has no faces.")
        self.v = np.asarray(v, np.float64)
        self.vt = np.asarray(vt, np.float64).reshape(-1, 2)
        self.tris = np.asarray(tris, np.int64)
        self.tri_uv = np.asarray(tri_uv, np.int64)
        self.tri_mat = tri_mat
        self.materials = mats
        if self.tris.min() < 0 or self.tris.max() >= len(self.v):
            raise DataFormatError(f"mesh {path} has a face index out of range.")

    def areas(self) -> np.ndarray:
        a, b, c = (self.v[self.tris[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def _read_mtl(path: Path) -> dict[str, dict]:
    mats: dict[str, dict] = {}
    if not path.is_file():
        return mats
    cur = None
    for line in path.read_text(errors="replace").splitlines():
        parts = line.split()
        if not parts:
            continue
        if parts[0] == "newmtl":
            cur = mats.setdefault(" ".join(parts[1:]), {"kd": (0.8, 0.8, 0.8), "map": None, "d": 1.0})
        elif cur is None:
            continue
        elif parts[0] == "Kd" and len(parts) >= 4:
            cur["kd"] = tuple(float(x) for x in parts[1:4])
        elif parts[0] == "map_Kd" and len(parts) > 1:
            tex = path.parent / parts[-1]
            cur["map"] = tex if tex.is_file() else None
        elif parts[0] == "d" and len(parts) > 1:
            cur["d"] = float(parts[1])
    return mats


def _read_rgb(path: Path) -> np.ndarray | None:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    return None if img is None else img[:, :, ::-1]


def _material_rgb(mat: dict | None) -> np.ndarray:
    """The mean colour (0..1) of a material: diffuse colour times its texture's mean."""
    if mat is None:
        return np.array([0.7, 0.7, 0.7])
    rgb = np.asarray(mat["kd"], float)
    if mat.get("map") is not None:
        img = _read_rgb(mat["map"])
        if img is not None:
            rgb = rgb * img.reshape(-1, 3).mean(0) / 255.0 if rgb.max() > 0 else img.reshape(-1, 3).mean(0) / 255.0
    # Glass and other transparent materials render opaque here: lighten them towards white.
    d = float(mat.get("d", 1.0))
    return np.clip(rgb * d + (1.0 - d) * 0.85, 0.0, 1.0)


def _write_png(path: Path, rgb: np.ndarray) -> None:
    import cv2

    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[:, :, ::-1])):
        raise DataFormatError(f"cannot write {path}.")


def _normals(v: np.ndarray, tris: np.ndarray, crease_deg: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """Normals for smooth shading with hard creases: a corner takes the area-weighted normal of all faces at
    its position (vertices at one position are welded) unless that differs from its own face's by more than
    ``crease_deg`` (box edges stay sharp, cylinders turn round). Returns (normals [K, 3], corner index [T, 3])."""
    a, b, c = (v[tris[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)  # length = twice the area: area weighting for free
    unit = face / np.maximum(np.linalg.norm(face, axis=1, keepdims=True), 1e-12)
    _, weld = np.unique(np.round(v, 6), axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    acc = np.zeros((weld.max() + 1, 3))
    for k in range(3):
        np.add.at(acc, weld[tris[:, k]], face)
    smooth = acc / np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-12)
    corner = np.empty(tris.shape, np.int64)
    cos_max = np.cos(np.radians(crease_deg))
    for k in range(3):
        w = weld[tris[:, k]]
        ok = (smooth[w] * unit).sum(1) > cos_max
        corner[:, k] = np.where(ok, w, len(smooth) + np.arange(len(tris)))
    return np.vstack([smooth, unit]), corner


def write_visual(mesh: ObjMesh, T: np.ndarray, out_dir: Path, flat_rgb=None) -> tuple[np.ndarray, str]:
    """Write ``visual.obj``/``visual.mtl``/``texture.png`` of ``mesh`` transformed by ``T`` (3 x 4 affine)
    into ``out_dir``; returns (vertices [N, 3] after the transform, the colour name of the largest surface).

    ``flat_rgb`` forces one flat colour (a source whose texture is absent)."""
    from lgdkit.scene.colors import nearest_color_name

    v = mesh.v @ T[:, :3].T + T[:, 3]
    names = sorted(set(mesh.tri_mat))
    areas = mesh.areas()
    single = len(names) == 1 and flat_rgb is None
    mat0 = mesh.materials.get(names[0]) if single else None
    keep_texture = single and mat0 is not None and mat0.get("map") is not None and len(mesh.vt) and \
        (mesh.tri_uv >= 0).all()
    if keep_texture:
        import cv2

        img = _read_rgb(mat0["map"])
        if img is None:
            keep_texture = False
        else:
            s = TEXTURE_MAX_PX / max(img.shape[:2])
            if s < 1:
                img = cv2.resize(img, (int(img.shape[1] * s), int(img.shape[0] * s)), interpolation=cv2.INTER_AREA)
            _write_png(out_dir / "texture.png", img)
            uv = mesh.vt
            corner_uv = mesh.tri_uv
            per_mat_rgb = {names[0]: img.reshape(-1, 3).mean(0) / 255.0}
    if not keep_texture:
        cols = {n: (np.asarray(flat_rgb, float) if flat_rgb is not None else _material_rgb(mesh.materials.get(n)))
                for n in names}
        per_mat_rgb = cols
        grid = int(np.ceil(np.sqrt(len(names))))
        atlas = np.zeros((grid * ATLAS_CELL_PX, grid * ATLAS_CELL_PX, 3), np.uint8)
        uv = np.zeros((len(names), 2))
        for k, n in enumerate(names):
            r, c = divmod(k, grid)
            atlas[r * ATLAS_CELL_PX:(r + 1) * ATLAS_CELL_PX, c * ATLAS_CELL_PX:(c + 1) * ATLAS_CELL_PX] = \
                np.round(cols[n] * 255).astype(np.uint8)
            # OBJ's v runs bottom-up.
            uv[k] = ((c + 0.5) / grid, 1.0 - (r + 0.5) / grid)
        _write_png(out_dir / "texture.png", atlas)
        index = {n: k for k, n in enumerate(names)}
        corner_uv = np.repeat(np.array([index[m] for m in mesh.tri_mat])[:, None], 3, axis=1)
    area_of: dict[str, float] = {}
    for m, a in zip(mesh.tri_mat, areas):
        area_of[m] = area_of.get(m, 0.0) + float(a)
    main = max(area_of, key=area_of.get)
    color = nearest_color_name(np.round(np.asarray(per_mat_rgb.get(main, (0.7, 0.7, 0.7))) * 255))
    normals, corner_n = _normals(v, mesh.tris)
    lines = ["mtllib visual.mtl", "usemtl textured"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += [f"vt {s:.5f} {t:.5f}" for s, t in uv]
    lines += [f"vn {x:.4f} {y:.4f} {z:.4f}" for x, y, z in normals]
    for tri, tuv, tn in zip(mesh.tris, corner_uv, corner_n):
        lines.append("f " + " ".join(f"{vi + 1}/{ti + 1}/{ni + 1}" for vi, ti, ni in zip(tri, tuv, tn)))
    (out_dir / "visual.obj").write_text("\n".join(lines) + "\n")
    (out_dir / "visual.mtl").write_text("newmtl textured\nKa 0 0 0\nKd 1 1 1\nKs 0.2 0.2 0.2\nNs 40\n"
                                        "map_Kd texture.png\n")
    return v, color


def _write_collision(visual_obj: Path, out: Path, given: ObjMesh | None, T: np.ndarray) -> None:
    """``collision.obj``: the source's own convex parts when it has them, else V-HACD of the visual mesh."""
    if given is not None:
        v = given.v @ T[:, :3].T + T[:, 3]
        lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
        lines += ["f " + " ".join(str(i + 1) for i in tri) for tri in given.tris]
        out.write_text("\n".join(lines) + "\n")
        return
    from lgdkit.bullet import new_client, quiet_fds

    client = new_client()
    try:
        with quiet_fds():  # V-HACD prints its whole log on stdout and stderr
            client.vhacd(str(visual_obj), str(out), str(out.with_suffix(".log")), resolution=50000,
                         maxNumVerticesPerCH=32)
    finally:
        client.disconnect()
    out.with_suffix(".log").unlink(missing_ok=True)
    if not out.is_file() or out.stat().st_size == 0:
        raise DataFormatError(f"V-HACD produced no collision mesh for {visual_obj}.")


def _normalise(v: np.ndarray, R: np.ndarray, scale_xyz: np.ndarray) -> np.ndarray:
    """3 x 4 affine: rotate by R, scale per axis, then centre the bounding box on the origin."""
    w = (v @ R.T) * scale_xyz
    centre = (w.min(0) + w.max(0)) / 2.0
    T = np.zeros((3, 4))
    T[:, :3] = R * scale_xyz[:, None]
    T[:, 3] = -centre
    return T


def _safe_id(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def _sh3d_items(root: Path):
    """(catalogue path, licence text, item dict) for each usable item of every .sh3f below root."""
    for cat in sorted(root.rglob("*.sh3f")):
        with zipfile.ZipFile(cat) as z:
            names = z.namelist()
            if "PluginFurnitureCatalog.properties" not in names:
                continue
            props = z.read("PluginFurnitureCatalog.properties").decode("latin-1")
            licence = z.read("LICENSE.TXT").decode("latin-1") if "LICENSE.TXT" in names else ""
            items: dict[int, dict] = {}
            for line in props.splitlines():
                m = re.match(r"(\w+)#(\d+)=(.*)", line.strip())
                if m:
                    items.setdefault(int(m.group(2)), {})[m.group(1)] = m.group(3)
            for k in sorted(items):
                it = items[k]
                if it.get("name") not in SH3D_ITEMS or "model" not in it:
                    continue
                try:
                    size_cm = np.array([float(it["width"]), float(it["depth"]), float(it["height"])])
                except (KeyError, ValueError):
                    continue
                if size_cm.max() / 100.0 > MAX_SIZE_M or size_cm.min() <= 0:
                    continue
                yield cat, licence, it


def _import_surfaces(root: Path, out: Path) -> dict:
    """Copy the surface-like texture images of every catalogue below ``root`` into ``out/surfaces`` (at most
    ``SURFACE_PX`` square); returns their provenance {file: {source, licence, from}}."""
    import cv2

    (out / "surfaces").mkdir(exist_ok=True)
    prov: dict[str, dict] = {}
    for cat in sorted(root.rglob("*.sh3f")):
        licence = "CC0-1.0" if "CC-0" in cat.stem else "CC-BY-3.0"
        with zipfile.ZipFile(cat) as z:
            lic_path = out / "LICENSES" / f"sweethome3d-{cat.stem}.txt"
            if not lic_path.exists() and "LICENSE.TXT" in z.namelist():
                lic_path.write_text(z.read("LICENSE.TXT").decode("latin-1"))
            for n in sorted(z.namelist()):
                base = n.rsplit("/", 1)[-1].lower()
                if "/" not in n or not base.endswith((".jpg", ".jpeg", ".png")):
                    continue
                if not any(w in base for w in SURFACE_WORDS):
                    continue
                img = cv2.imdecode(np.frombuffer(z.read(n), np.uint8), cv2.IMREAD_COLOR)
                if img is None or min(img.shape[:2]) < 128:
                    continue
                img = cv2.resize(img, (SURFACE_PX, SURFACE_PX), interpolation=cv2.INTER_AREA)
                name = _safe_id(f"{cat.stem}_{n.rsplit('.', 1)[0]}") + ".png"
                cv2.imwrite(str(out / "surfaces" / name), img)
                prov[name] = {"source": "sweethome3d", "licence": licence, "from": f"{cat.name}:{n}",
                              "licence_file": f"LICENSES/sweethome3d-{cat.stem}.txt"}
    (out / "surfaces.json").write_text(json.dumps(prov, indent=1) + "\n")
    return prov


def build_library(out_dir, sweethome3d=None, ycb=None, progress: bool = True) -> dict:
    """Import the named sources into an asset library at ``out_dir`` (written atomically: a temporary folder
    renamed at the end); returns the library's summary."""
    from lgdkit.logutil import progress as progress_bar
    from lgdkit.scene.assets import AssetLibrary
    from lgdkit.scene.objects import CATEGORIES

    if sweethome3d is None and ycb is None:
        raise InputError("name at least one source: --sweethome3d DIR and/or --ycb DIR (scripts/get_assets.sh).")
    out = Path(out_dir).absolute()
    if out.exists() and not (out / INDEX_FILE).is_file():
        raise InputError(f"{out} exists and is not an asset library: choose a new folder.")
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "meshes").mkdir(parents=True)
    (tmp / "LICENSES").mkdir()
    records = []

    def split_of(cat: str) -> str:
        known = CATEGORIES.get(cat)
        return known.split if known is not None else ("new" if cat in NEW_CATEGORIES else "base")

    def noun_of(cat: str, noun: str) -> str:
        known = CATEGORIES.get(cat)
        return known.noun if known is not None else noun

    jobs = []
    if sweethome3d is not None:
        root = Path(sweethome3d)
        if not root.exists():
            raise InputError(f"--sweethome3d {root} does not exist (scripts/get_assets.sh fetches it).")
        jobs += [("sweethome3d", x) for x in _sh3d_items(root)]
        if not jobs:
            raise InputError(f"no Sweet Home 3D catalogue (*.sh3f) with known items below {root}.")
    if ycb is not None:
        root = Path(ycb)
        dirs = sorted(d for d in root.rglob("Ycb*") if d.is_dir() and d.name in YCB_ITEMS)
        if not dirs:
            raise InputError(f"no YCB object folders (YcbBanana, ...) below {root}.")
        jobs += [("ycb", d) for d in dirs]
    bar = progress_bar(total=len(jobs), desc="assets", **({} if progress else {"disable": True}))
    seen_ids: set[str] = set()
    sh3d_extract = tmp / "_src"
    for source, job in jobs:
        if source == "sweethome3d":
            cat_file, licence, it = job
            lic_name = f"sweethome3d-{cat_file.stem}"
            lic_path = tmp / "LICENSES" / f"{lic_name}.txt"
            if not lic_path.exists():
                lic_path.write_text(licence)
            model = it["model"].lstrip("/")
            folder = model.rsplit("/", 1)[0]
            dest = sh3d_extract / cat_file.stem
            with zipfile.ZipFile(cat_file) as zz:
                for n in zz.namelist():
                    if n.startswith(folder + "/") and not n.endswith("/"):
                        zz.extract(n, dest)
            mesh = ObjMesh(dest / model)
            R = np.eye(3)
            if "modelRotation" in it:
                R = np.array([float(x) for x in it["modelRotation"].split()]).reshape(3, 3)
            # Sweet Home 3D models are y up: rotate to z up ((x, y, z) -> (x, -z, y)), then scale each axis to
            # the catalogue's width (x), depth (y) and height (z).
            R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]) @ R
            w = mesh.v @ R.T
            ext = np.maximum(w.max(0) - w.min(0), 1e-9)
            size = np.array([float(it["width"]), float(it["depth"]), float(it["height"])]) / 100.0
            T = _normalise(mesh.v, R, size / ext)
            category, noun = SH3D_ITEMS[it["name"]]
            aid = _safe_id(f"sh3d_{cat_file.stem}_{it['name']}")
            lic_short = "CC0-1.0" if "CC-0" in cat_file.stem or "Zero" in licence[:300] else "CC-BY-3.0"
            author, given, flat = it.get("creator", ""), None, None
            name = it["name"]
            mass = None
        else:
            d = job
            lic_name = "ycb"
            lic_path = tmp / "LICENSES" / "ycb.txt"
            if not lic_path.exists():
                lic_path.write_text("YCB object and model set (Calli et al. 2015), meshes under CC BY 4.0 "
                                    "(https://www.ycbbenchmarks.com/), as packaged for pybullet by "
                                    "eleramp/pybullet-object-models (repository licence LGPL-2.1).\n")
            category, noun, mass, rgb = YCB_ITEMS[d.name]
            objs = sorted(p for p in d.glob("*.obj") if not p.name.startswith("collision"))
            # Where the snapshot lacks the visual mesh, its convex collision parts stand in for it (coarser,
            # the same shape and size), in the object's flat colour.
            objs = objs or sorted(d.glob("collision_vhacd.obj"))
            if not objs:
                log.warning("skipping %s: no mesh", d)
                bar.update(1)
                continue
            mesh = ObjMesh(objs[0])
            has_tex = any(m.get("map") is not None for m in mesh.materials.values())
            flat = None if has_tex else rgb
            T = _normalise(mesh.v, np.eye(3), np.ones(3))
            given = ObjMesh(d / "collision_vhacd.obj") if (d / "collision_vhacd.obj").is_file() else None
            aid = _safe_id(d.name)
            lic_short, author, name = "CC-BY-4.0", "YCB", d.name
        base, k = aid, 2
        while aid in seen_ids:
            aid, k = f"{base}_{k}", k + 1
        seen_ids.add(aid)
        mdir = tmp / "meshes" / aid
        mdir.mkdir()
        v, color = write_visual(mesh, T, mdir, flat_rgb=flat)
        _write_collision(mdir / "visual.obj", mdir / "collision.obj", given, T)
        size = v.max(0) - v.min(0)
        records.append({
            "id": aid, "category": category, "noun": noun_of(category, noun), "split": split_of(category),
            "name": name, "source": source, "licence": lic_short, "licence_file": f"LICENSES/{lic_name}.txt",
            "author": author, "size_m": [round(float(s), 4) for s in size],
            "mass_kg": round(float(mass if mass else max(0.02, min(1.5, BOX_DENSITY * float(np.prod(size))))), 3),
            "friction": 0.9, "color": color,
        })
        bar.update(1)
    bar.close()
    shutil.rmtree(sh3d_extract, ignore_errors=True)
    if sweethome3d is not None:
        _import_surfaces(Path(sweethome3d), tmp)
    (tmp / INDEX_FILE).write_text(json.dumps({"format": ASSETS_FORMAT, "assets": records}, indent=1) + "\n")
    summary = AssetLibrary(tmp).summary()
    if out.exists():
        shutil.rmtree(out)
    os.replace(tmp, out)
    summary["root"] = str(out)
    return summary
