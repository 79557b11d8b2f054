"""Mesh assets of real objects: a local folder the data engine and the sim read (never download).

Layout of an asset library (``lgdkit data assets build`` writes one, ``lgdkit data assets check`` reads it)::

    <root>/assets.json            {"format": "lgdkit-assets-1", "assets": [ {...}, ... ]}
    <root>/meshes/<id>/visual.obj (+ visual.mtl, texture.png)   metres, z up, centred on its bounding box
    <root>/meshes/<id>/collision.obj                            convex parts (pybullet's V-HACD)
    <root>/surfaces/<name>.png    photographic surface textures (wood, stone, fabric) for tables and floors
    <root>/surfaces.json          {"<name>.png": {"source", "licence", "from"}} for each surface
    <root>/LICENSES/<source>.txt                                the licence text of each source

An asset record: ``id``, ``category`` (the scene library's key, e.g. ``mug``), ``noun`` (what prompts call
the category), ``split`` (``base``/``new``, the category's split), ``name`` (the source's own name),
``source``, ``licence``, ``author``, ``size_m`` [x, y, z] (bounding box after import), ``mass_kg``,
``friction``, ``color`` (colour name of its largest surface, ``lgdkit.scene.colors``).

Meshes are normalised at import (units, up axis, centre), so building an asset needs no per-asset
transform: the body rests with its bounding box bottom on the table. An asset category that the procedural
library also has (``mug``, ``knife``, ...) keeps that category's split and noun.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from lgdkit.errors import DataFormatError, InputError

ASSETS_FORMAT = "lgdkit-assets-1"
INDEX_FILE = "assets.json"
SPLITS = ("base", "new")
LIBRARY_VERSIONS = (1, 2, 3, 4, 5)


@dataclass(frozen=True)
class Asset:
    """One mesh instance (see the module docstring for the fields)."""

    id: str
    category: str
    noun: str
    split: str
    name: str
    source: str
    licence: str
    author: str
    size_m: tuple
    mass_kg: float
    friction: float
    color: str
    visual: Path
    collision: Path
    texture: Path

    @property
    def half_xy_m(self) -> tuple[float, float]:
        return float(self.size_m[0]) / 2.0, float(self.size_m[1]) / 2.0


class AssetLibrary:
    """An asset folder, read and checked once: ``assets`` (list), ``by_category`` {category: [Asset]},
    ``categories`` {category: CategorySpec} for every category that has assets (one part, ``body``), and
    ``root``. Every file an asset names must exist; a bad record is one clear ``DataFormatError``."""

    def __init__(self, root):
        from lgdkit.scene.colors import COLOR_NAMES
        from lgdkit.scene.objects import CATEGORIES, CategorySpec

        self.root = Path(root).expanduser().absolute()
        index = self.root / INDEX_FILE
        if self.root.is_file():
            hint = f" (give its folder, {self.root.parent})" if self.root.name == INDEX_FILE else ""
            raise InputError(f"{self.root} is a file, not an asset library folder{hint}.")
        if not index.is_file():
            raise InputError(f"{self.root} is not an asset library (no {INDEX_FILE}); build one with "
                             "'lgdkit data assets build' (docs/formats.md, 'Asset libraries').")
        from lgdkit.jsonio import read_json

        doc = read_json(index, "asset index")
        if not isinstance(doc, dict) or doc.get("format") != ASSETS_FORMAT or not isinstance(doc.get("assets"), list):
            raise DataFormatError(f"{index} is not an lgdkit asset index (format {ASSETS_FORMAT!r} expected).")
        # The library version (lgdkit data assets build --library-version): absent in a version-1 index.
        self.version = doc.get("version", 1)
        if self.version not in LIBRARY_VERSIONS:
            raise DataFormatError(f"{index}: library version {self.version!r} is not one of "
                                  f"{', '.join(map(str, LIBRARY_VERSIONS))} (a newer lgdkit built it?).")
        self.assets: list[Asset] = []
        seen: set[str] = set()
        for k, rec in enumerate(doc["assets"]):
            a = self._asset(rec, k, index, COLOR_NAMES)
            if a.id in seen:
                raise DataFormatError(f"{index}: asset id {a.id!r} is used twice.")
            seen.add(a.id)
            known = CATEGORIES.get(a.category)
            if known is not None and (known.split != a.split):
                raise DataFormatError(f"{index}: asset {a.id!r} puts category {a.category!r} in split {a.split!r}, "
                                      f"but the procedural library has it in {known.split!r}.")
            self.assets.append(a)
        if not self.assets:
            raise DataFormatError(f"{index} lists no assets.")
        self.by_id: dict[str, Asset] = {a.id: a for a in self.assets}
        surf = self.root / "surfaces"
        self.surfaces: list[str] = sorted(p.name for p in surf.glob("*.png")) if surf.is_dir() else []
        self.by_category: dict[str, list[Asset]] = {}
        for a in self.assets:
            self.by_category.setdefault(a.category, []).append(a)
        self.categories: dict = {}
        for cat, group in sorted(self.by_category.items()):
            if len({a.split for a in group}) > 1 or len({a.noun for a in group}) > 1:
                raise DataFormatError(f"{index}: the assets of category {cat!r} disagree on its split or noun.")
            known = CATEGORIES.get(cat)
            self.categories[cat] = known if known is not None else CategorySpec(
                cat, group[0].noun, ("body",), "body", split=group[0].split)

    def _asset(self, rec, k: int, index: Path, color_names) -> Asset:
        where = f"{index}: asset {k}"
        if not isinstance(rec, dict):
            raise DataFormatError(f"{where} is not an object.")
        try:
            aid = str(rec["id"])
            size = tuple(float(v) for v in rec["size_m"])
            a = Asset(
                id=aid, category=str(rec["category"]), noun=str(rec["noun"]), split=str(rec["split"]),
                name=str(rec.get("name", aid)), source=str(rec["source"]), licence=str(rec["licence"]),
                author=str(rec.get("author", "")), size_m=size, mass_kg=float(rec["mass_kg"]),
                friction=float(rec.get("friction", 0.9)), color=str(rec["color"]),
                visual=self.root / "meshes" / aid / "visual.obj",
                collision=self.root / "meshes" / aid / "collision.obj",
                texture=self.root / "meshes" / aid / "texture.png",
            )
        except (KeyError, TypeError, ValueError) as e:
            raise DataFormatError(f"{where} has a missing or malformed field ({e}).") from None
        if "/" in aid or aid.startswith(".") or not aid:
            raise DataFormatError(f"{where}: id {aid!r} must be a plain folder name.")
        if a.split not in SPLITS:
            raise DataFormatError(f"{where} ({aid}): split {a.split!r} is not one of {', '.join(SPLITS)}.")
        if len(size) != 3 or not all(0.002 < s < 1.0 for s in size):
            raise DataFormatError(f"{where} ({aid}): size_m {list(size)} must be 3 sizes between 2 mm and 1 m.")
        if not 0.001 <= a.mass_kg <= 20.0 or not 0.05 <= a.friction <= 3.0:
            raise DataFormatError(f"{where} ({aid}): mass_kg or friction out of range.")
        if a.color not in color_names:
            raise DataFormatError(f"{where} ({aid}): colour {a.color!r} is not a known colour name.")
        for path in (a.visual, a.collision, a.texture):
            if not path.is_file():
                raise DataFormatError(f"asset {aid!r} is incomplete: {path} is missing (rebuild the library).")
            if path.stat().st_size == 0:
                raise DataFormatError(f"asset {aid!r} is corrupt: {path} is empty (rebuild the library).")
        return a

    def verify(self) -> None:
        """Read every asset's files through (what ``lgdkit data assets check`` does; the generator only checks
        that they exist): each OBJ must hold vertices and faces whose indices are in range, each texture
        must decode. A bad file is one ``DataFormatError`` naming the asset and the file."""
        import cv2

        from lgdkit.scene.asset_import import ObjMesh  # the importer's OBJ reader and its checks

        for a in self.assets:
            for path in (a.visual, a.collision):
                try:
                    ObjMesh(path)
                except DataFormatError as e:
                    raise DataFormatError(f"asset {a.id!r} is corrupt: {str(e).rstrip('.')} "
                                          "(rebuild the library).") from None
            if cv2.imread(str(a.texture), cv2.IMREAD_UNCHANGED) is None:
                raise DataFormatError(f"asset {a.id!r} is corrupt: {a.texture} is not a readable image "
                                      "(rebuild the library).")

    def summary(self) -> dict:
        """Counts per split and source, and the licences: what ``lgdkit data assets check`` prints."""
        cats = {s: sorted(c for c, spec in self.categories.items() if spec.split == s) for s in SPLITS}
        per_source: dict[str, int] = {}
        licences: dict[str, list[str]] = {}
        for a in self.assets:
            per_source[a.source] = per_source.get(a.source, 0) + 1
            licences[a.source] = sorted({*licences.get(a.source, []), a.licence})
        return {"root": str(self.root), "version": self.version, "assets": len(self.assets),
                "categories": len(self.categories),
                "categories_per_split": {s: len(v) for s, v in cats.items()}, "category_names": cats,
                "assets_per_source": per_source, "licences": licences, "surfaces": len(self.surfaces)}


@lru_cache(maxsize=4)
def load_assets(root: str) -> AssetLibrary:
    """The asset library at ``root``, read once per process (workers rebuild scenes from it many times)."""
    return AssetLibrary(root)


def scene_categories(assets: AssetLibrary | None = None) -> dict:
    """Every category a scene may hold: the procedural library's, plus those only the assets have."""
    from lgdkit.scene.objects import CATEGORIES

    return {**CATEGORIES, **(assets.categories if assets is not None else {})}


def spec_categories(spec) -> dict:
    """``scene_categories`` for a ``SceneSpec`` (its own asset library, if it names one)."""
    return scene_categories(load_assets(spec.assets) if getattr(spec, "assets", None) else None)


def category_split(assets: AssetLibrary | None = None) -> dict[str, list[str]]:
    """``{"base": [...], "new": [...]}`` over ``scene_categories(assets)`` (each category's own split)."""
    cats = scene_categories(assets)
    return {s: [c for c, spec in cats.items() if spec.split == s] for s in SPLITS}


def object_parts(obj, categories: dict) -> tuple:
    """The part names of a scene object: its category's parts, or ``("body",)`` for a mesh asset (one link)."""
    return ("body",) if getattr(obj, "asset", None) else tuple(categories[obj.category].parts)


def grasp_part_index(obj, categories: dict) -> int:
    """The part object-level prompts target: the category's grasp part, or all of a mesh asset (part 0)."""
    return 0 if getattr(obj, "asset", None) else categories[obj.category].grasp_part_index
