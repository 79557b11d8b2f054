"""The object library: everyday categories built from primitives (plus a few pybullet_data meshes).

Each category has named parts; every part becomes its own pybullet link, so the segmentation mask separates
them. Geometry is given in an object frame with z up and the object resting on z = 0 in its usual pose
(mugs upright, knives flat); ``make_parts`` re-centres it on its bounding-box centre. Sizes are in metres and
realistic; ``scale`` (per instance) and the per-instance ``rng`` vary sizes and proportions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Prim:
    """One primitive of a part, in the object frame.

    ``shape``: ``box`` (``dims`` = half extents x, y, z), ``cyl`` (``dims`` = radius, length; axis along the
    primitive's local z) or ``sphere`` (``dims`` = radius,). ``pos`` in metres, ``rpy`` in radians.
    """

    shape: str
    dims: tuple
    pos: tuple
    rpy: tuple = (0.0, 0.0, 0.0)

    def volume_m3(self) -> float:
        if self.shape == "box":
            return 8.0 * self.dims[0] * self.dims[1] * self.dims[2]
        if self.shape == "cyl":
            return np.pi * self.dims[0] ** 2 * self.dims[1]
        return 4.0 / 3.0 * np.pi * self.dims[0] ** 3

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounds in the object frame (a conservative box around the rotated primitive)."""
        from lgdkit.se3 import rpy_to_R

        if self.shape == "box":
            half = np.array(self.dims, float)
        elif self.shape == "cyl":
            half = np.array([self.dims[0], self.dims[0], self.dims[1] / 2.0])
        else:
            half = np.full(3, self.dims[0], float)
        R = np.abs(rpy_to_R(self.rpy))
        ext = R @ half
        c = np.array(self.pos, float)
        return c - ext, c + ext


@dataclass(frozen=True)
class Part:
    """A named part: a list of primitives; becomes one link."""

    name: str
    prims: tuple


@dataclass(frozen=True)
class CategorySpec:
    """A category of the library.

    name: key used in specs and datasets (``teddy_bear``); noun: what prompts call it (``teddy bear``);
    parts: part names in link order (part index = position); grasp_part: the part people grasp, the target
    of object-level prompts; split: default ``base`` (seen) or ``new`` (unseen) category split;
    mesh: a pybullet_data URDF for mesh categories (one part), else None, with ``mesh_scale`` and its
    footprint ``mesh_half_xy_m`` at that scale; lying: True when the object rests
    on its side and may roll (gets rolling friction).
    """

    name: str
    noun: str
    parts: tuple
    grasp_part: str
    split: str = "base"
    mesh: str | None = None
    mesh_scale: float = 1.0
    mesh_half_xy_m: tuple = (0.05, 0.05)
    lying: bool = False
    density: float = 600.0

    @property
    def grasp_part_index(self) -> int:
        return self.parts.index(self.grasp_part)


def _box(hx, hy, hz, x=0.0, y=0.0, z=None, rpy=(0.0, 0.0, 0.0)):
    return Prim("box", (hx, hy, hz), (x, y, hz if z is None else z), rpy)


def _cyl_x(r, length, x=0.0, y=0.0, z=None):
    """A cylinder lying along x."""
    return Prim("cyl", (r, length), (x, y, r if z is None else z), (0.0, np.pi / 2, 0.0))


def _cyl_z(r, length, x=0.0, y=0.0, z0=0.0):
    """An upright cylinder whose bottom is at z0."""
    return Prim("cyl", (r, length), (x, y, z0 + length / 2.0))


def _mug(u, rng):
    r, h = u(0.035, 0.045), u(0.08, 0.10)
    t, reach = u(0.006, 0.008), u(0.025, 0.035)
    hw = u(0.006, 0.009)
    body = (_cyl_z(r, h),)
    handle = (
        _box(reach / 2 + 0.004, hw, t, x=r + reach / 2 - 0.004, z=0.78 * h),
        _box(reach / 2 + 0.004, hw, t, x=r + reach / 2 - 0.004, z=0.25 * h),
        _box(t, hw, 0.27 * h, x=r + reach, z=0.515 * h),
    )
    return [("body", body), ("handle", handle)]


def _cup(u, rng):
    return [("body", (_cyl_z(u(0.03, 0.04), u(0.07, 0.10)),))]


def _knife(u, rng):
    lb, wb, tb = u(0.09, 0.13), u(0.010, 0.014), 0.0015
    lh, wh, th = u(0.08, 0.11), u(0.008, 0.011), u(0.006, 0.009)
    return [("blade", (_box(lb / 2, wb, tb, x=lb / 2),)), ("handle", (_box(lh / 2, wh, th, x=-lh / 2),))]


def _spoon(u, rng):
    rb = u(0.016, 0.022)
    lh = u(0.10, 0.13)
    return [
        ("bowl", (Prim("cyl", (rb, 0.008), (rb, 0.0, 0.004)),)),
        ("handle", (_box(lh / 2, u(0.005, 0.007), 0.003, x=-lh / 2),)),
    ]


def _fork(u, rng):
    lt, lh = u(0.035, 0.045), u(0.10, 0.13)
    tw = u(0.011, 0.014)
    tines = [_box(0.006, tw, 0.002, x=0.006)]
    for k in range(4):
        y = (-1.5 + k) * tw / 2.0
        tines.append(_box(lt / 2, 0.0012, 0.002, x=0.012 + lt / 2, y=y))
    return [("tines", tuple(tines)), ("handle", (_box(lh / 2, u(0.005, 0.007), 0.003, x=-lh / 2),))]


def _hammer(u, rng):
    lh, rh = u(0.20, 0.27), u(0.010, 0.014)
    hx, hy = u(0.014, 0.018), u(0.045, 0.06)
    return [
        ("head", (_box(hx, hy, hx, x=lh / 2 + hx),)),
        ("handle", (_cyl_x(rh, lh, z=hx),)),
    ]


def _screwdriver(u, rng):
    rh, lh = u(0.013, 0.017), u(0.08, 0.10)
    ls = u(0.08, 0.12)
    return [
        ("shaft", (_cyl_x(0.003, ls, x=lh / 2 + ls / 2, z=rh),)),
        ("handle", (_cyl_x(rh, lh),)),
    ]


def _bottle(u, rng):
    rb, lb = u(0.030, 0.040), u(0.13, 0.18)
    rn, ln = u(0.011, 0.014), u(0.035, 0.05)
    lc = u(0.012, 0.018)
    return [
        ("body", (_cyl_x(rb, lb),)),
        ("neck", (_cyl_x(rn, ln, x=lb / 2 + ln / 2, z=rb),)),
        ("cap", (_cyl_x(rn + 0.002, lc, x=lb / 2 + ln + lc / 2, z=rb),)),
    ]


def _pan(u, rng):
    r, h = u(0.08, 0.10), u(0.025, 0.035)
    lh = u(0.13, 0.17)
    return [
        ("body", (_cyl_z(r, h),)),
        ("handle", (_box(lh / 2, u(0.009, 0.012), 0.006, x=r + lh / 2 - 0.005, z=h - 0.006),)),
    ]


def _spatula(u, rng):
    lb, wb = u(0.06, 0.08), u(0.025, 0.035)
    lh = u(0.13, 0.17)
    return [
        ("blade", (_box(lb / 2, wb, 0.002, x=lb / 2),)),
        ("handle", (_box(lh / 2, u(0.006, 0.008), 0.005, x=-lh / 2),)),
    ]


def _toothbrush(u, rng):
    lh = u(0.13, 0.16)
    return [
        ("head", (_box(u(0.011, 0.014), u(0.005, 0.007), 0.009, x=0.012),)),
        ("handle", (_box(lh / 2, u(0.005, 0.007), 0.005, x=-lh / 2),)),
    ]


def _marker(u, rng):
    r, lb, lc = u(0.007, 0.010), u(0.09, 0.12), u(0.03, 0.045)
    return [("body", (_cyl_x(r, lb),)), ("cap", (_cyl_x(r + 0.0012, lc, x=lb / 2 + lc / 2, z=r),))]


def _wrench(u, rng):
    lh, wh = u(0.12, 0.17), u(0.008, 0.011)
    jw = u(0.016, 0.022)
    head = (
        _box(0.008, jw, 0.004, x=0.008),
        _box(0.012, 0.005, 0.004, x=0.024, y=jw - 0.005),
        _box(0.012, 0.005, 0.004, x=0.024, y=-(jw - 0.005)),
    )
    return [("head", head), ("handle", (_box(lh / 2, wh, 0.004, x=-lh / 2),))]


def _bowl(u, rng):
    r, h = u(0.035, 0.045), u(0.035, 0.05)
    return [("bowl", (_cyl_z(r, h),))]


def _box_obj(u, rng):
    return [("box", (_box(u(0.025, 0.04), u(0.015, 0.035), u(0.015, 0.03)),))]


def _ball(u, rng):
    r = u(0.025, 0.035)
    return [("ball", (Prim("sphere", (r,), (0.0, 0.0, r)),))]


def _can(u, rng):
    r, h = u(0.030, 0.036), u(0.09, 0.12)
    return [("body", (_cyl_z(r, h),)), ("tab", (_box(0.008, 0.005, 0.0015, x=r * 0.45, z=h + 0.0015),))]


def _banana(u, rng):
    r = u(0.014, 0.019)
    radius, arc = u(0.10, 0.14), u(0.9, 1.2)
    segs = []
    n = 6
    for k in range(n):
        a = -arc / 2 + arc * (k + 0.5) / n
        seg_len = radius * arc / n * 1.15
        x, y = radius * np.sin(a), radius * (1 - np.cos(a)) - radius * (1 - np.cos(arc / 2)) / 2
        taper = 1.0 - 0.35 * abs(a) / (arc / 2)
        segs.append(Prim("cyl", (r * taper, seg_len), (x, y, r), (0.0, np.pi / 2, float(a))))
    a_end = arc / 2
    sx = radius * np.sin(a_end) + 0.012 * np.cos(a_end)
    sy = radius * (1 - np.cos(a_end)) - radius * (1 - np.cos(arc / 2)) / 2 + 0.012 * np.sin(a_end)
    stem = (Prim("cyl", (0.004, 0.02), (sx, sy, r), (0.0, np.pi / 2, float(a_end))),)
    return [("body", tuple(segs)), ("stem", stem)]


def _scissors(u, rng):
    lb = u(0.07, 0.09)
    spread = u(0.10, 0.22)
    blades = tuple(
        Prim("box", (lb / 2, 0.004, 0.0015), (lb / 2 * np.cos(s), lb / 2 * np.sin(s), 0.0015), (0, 0, s))
        for s in (spread / 2, -spread / 2)
    )
    ring = u(0.011, 0.014)
    handles = tuple(
        _box(ring, ring * 0.8, 0.004, x=-0.012 - ring, y=sgn * (ring * 0.9)) for sgn in (1.0, -1.0)
    )
    return [("blades", blades), ("handles", handles)]


def _pencil(u, rng):
    lb = u(0.12, 0.17)
    return [("body", (_cyl_x(0.0045, lb),)), ("tip", (_cyl_x(0.0025, 0.018, x=lb / 2 + 0.009, z=0.0045),))]


def _teapot(u, rng):
    r, h = u(0.05, 0.065), u(0.08, 0.11)
    reach, t = u(0.03, 0.04), 0.007
    hw = u(0.007, 0.009)
    handle = (
        _box(reach / 2 + 0.004, hw, t, x=r + reach / 2 - 0.004, z=0.8 * h),
        _box(reach / 2 + 0.004, hw, t, x=r + reach / 2 - 0.004, z=0.3 * h),
        _box(t, hw, 0.25 * h, x=r + reach, z=0.55 * h),
    )
    ls = u(0.04, 0.06)
    spout = (Prim("cyl", (0.008, ls), (-r - ls / 2 + 0.01, 0.0, 0.5 * h), (0.0, -np.pi / 2 + 0.5, 0.0)),)
    return [("body", (_cyl_z(r, h),)), ("handle", handle), ("spout", spout)]


def _flashlight(u, rng):
    rb, lb = u(0.012, 0.016), u(0.10, 0.14)
    rh, lh = u(0.020, 0.026), u(0.035, 0.05)
    return [("head", (_cyl_x(rh, lh, x=lb / 2 + lh / 2),)), ("body", (_cyl_x(rb, lb, z=rh),))]


def _sponge(u, rng):
    return [("sponge", (_box(u(0.035, 0.05), u(0.022, 0.032), u(0.01, 0.018)),))]


CATEGORIES: dict[str, CategorySpec] = {
    c.name: c
    for c in (
        CategorySpec("mug", "mug", ("body", "handle"), "handle"),
        CategorySpec("cup", "cup", ("body",), "body"),
        CategorySpec("knife", "knife", ("blade", "handle"), "handle", density=3000.0),
        CategorySpec("spoon", "spoon", ("bowl", "handle"), "handle", density=4000.0),
        CategorySpec("fork", "fork", ("tines", "handle"), "handle", density=4000.0),
        CategorySpec("hammer", "hammer", ("head", "handle"), "handle"),
        CategorySpec("screwdriver", "screwdriver", ("shaft", "handle"), "handle", lying=True),
        CategorySpec("bottle", "bottle", ("body", "neck", "cap"), "body", lying=True, density=300.0),
        CategorySpec("pan", "pan", ("body", "handle"), "handle", density=400.0),
        CategorySpec("spatula", "spatula", ("blade", "handle"), "handle", split="new"),
        CategorySpec("toothbrush", "toothbrush", ("head", "handle"), "handle"),
        CategorySpec("marker", "marker", ("body", "cap"), "body", lying=True),
        CategorySpec("wrench", "wrench", ("head", "handle"), "handle", split="new", density=2000.0),
        CategorySpec("bowl", "bowl", ("bowl",), "bowl", split="new", density=300.0),
        CategorySpec("box", "box", ("box",), "box", density=200.0),
        CategorySpec("ball", "ball", ("ball",), "ball", split="new", lying=True, density=150.0),
        CategorySpec("can", "can", ("body", "tab"), "body", split="new", density=300.0),
        CategorySpec("banana", "banana", ("body", "stem"), "body", density=900.0),
        CategorySpec("scissors", "scissors", ("blades", "handles"), "handles", density=3000.0),
        CategorySpec("pencil", "pencil", ("body", "tip"), "body", split="new", lying=True),
        CategorySpec("teapot", "teapot", ("body", "handle", "spout"), "handle", split="new", density=250.0),
        CategorySpec("flashlight", "flashlight", ("head", "body"), "body", split="new", lying=True),
        CategorySpec("sponge", "sponge", ("sponge",), "sponge", density=60.0),
        CategorySpec("duck", "toy duck", ("body",), "body", mesh="duck_vhacd.urdf", mesh_scale=0.9,
                     mesh_half_xy_m=(0.041, 0.038)),
        CategorySpec("teddy_bear", "teddy bear", ("body",), "body", split="new", mesh="teddy_vhacd.urdf",
                     mesh_half_xy_m=(0.042, 0.051)),
        CategorySpec("lego_brick", "lego brick", ("brick",), "brick", mesh="lego/lego.urdf", mesh_scale=1.4,
                     mesh_half_xy_m=(0.024, 0.024)),
        CategorySpec("jenga_block", "wooden block", ("block",), "block", mesh="jenga/jenga.urdf",
                     mesh_scale=0.6, mesh_half_xy_m=(0.045, 0.015)),
    )
}

_BUILDERS = {
    "mug": _mug, "cup": _cup, "knife": _knife, "spoon": _spoon, "fork": _fork, "hammer": _hammer,
    "screwdriver": _screwdriver, "bottle": _bottle, "pan": _pan, "spatula": _spatula,
    "toothbrush": _toothbrush, "marker": _marker, "wrench": _wrench, "bowl": _bowl, "box": _box_obj,
    "ball": _ball, "can": _can, "banana": _banana, "scissors": _scissors, "pencil": _pencil,
    "teapot": _teapot, "flashlight": _flashlight, "sponge": _sponge,
}


def default_split() -> dict[str, list[str]]:
    """The fixed default category split ``{"base": [...], "new": [...]}`` (about 70 % / 30 %)."""
    return {
        s: [c.name for c in CATEGORIES.values() if c.split == s] for s in ("base", "new")
    }


@dataclass
class PartGeometry:
    """A built part: its name and primitives in the re-centred object frame."""

    name: str
    prims: list = field(default_factory=list)


def make_parts(category: str, shape_seed: int, scale: float) -> list[PartGeometry]:
    """Primitive geometry of one instance (deterministic for ``shape_seed`` and ``scale``).

    Returns one ``PartGeometry`` per part, in ``CATEGORIES[category].parts`` order, with coordinates
    relative to the bounding-box centre of the whole object. Mesh categories return ``[]``.
    """
    spec = CATEGORIES[category]
    if spec.mesh is not None:
        return []
    rng = np.random.default_rng(shape_seed)

    def u(a, b):
        return float(rng.uniform(a, b) * scale)

    parts = _BUILDERS[category](u, rng)
    names = [n for n, _ in parts]
    if tuple(names) != spec.parts:  # pragma: no cover - a library bug, caught by the tests
        raise AssertionError(f"{category}: parts {names} != {spec.parts}")
    lo = np.min([p.bounds()[0] for _, prims in parts for p in prims], axis=0)
    hi = np.max([p.bounds()[1] for _, prims in parts for p in prims], axis=0)
    centre = (lo + hi) / 2.0
    out = []
    for name, prims in parts:
        moved = [Prim(p.shape, tuple(float(d) for d in p.dims), tuple(np.array(p.pos) - centre), p.rpy)
                 for p in prims]
        out.append(PartGeometry(name, moved))
    return out


def half_height(parts: list[PartGeometry]) -> float:
    """Half of the object's height in its rest pose (metres)."""
    return float(max(p.bounds()[1][2] for part in parts for p in part.prims))


def footprint_half_xy(parts: list[PartGeometry]) -> tuple[float, float]:
    """Half sizes (m) of the object's footprint rectangle in its own frame (it is centred on the origin)."""
    hi = np.max([np.maximum(np.abs(p.bounds()[0][:2]), np.abs(p.bounds()[1][:2]))
                 for part in parts for p in part.prims], axis=0)
    return float(hi[0]), float(hi[1])
