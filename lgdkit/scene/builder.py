"""Scene specs (JSON-able, sampled from an rng) and building them in a pybullet client.

World frame: z up, the table top at ``spec.table.top_z`` (0 by default), the workspace centred on the
world origin. ``build_scene`` adds the table, a floor/background and the objects to a client (it does not
reset the client, so a robot may already be loaded); ``settle`` lets the dropped objects come to rest.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Sequence

import numpy as np

from lgdkit.errors import InputError
from lgdkit.scene import colors
from lgdkit.scene.objects import CATEGORIES, footprint_half_xy, half_height, make_parts
from lgdkit.scene.textures import load_texture, sample_texture_name
from lgdkit.se3 import rpy_to_quat_xyzw

STYLES = ("randomized", "plain")
# Objects are placed inside this square (half side, metres) around the workspace centre.
WORKSPACE_HALF_M = 0.13
# Lighter parts make pybullet's contacts jitter under a gripper's force.
MIN_PART_MASS_KG = 0.01
# Free space kept between neighbouring objects' footprints (m).
PLACEMENT_GAP_M = 0.01
# Spawn objects this far above their rest height, so they drop only a little.
DROP_HEIGHT_M = 0.004
# A size word is used only when the instances' scales differ by at least this ratio.
SIZE_WORD_RATIO = 1.25
# Colours used for accent parts (e.g. a black handle on a red knife).
ACCENT_COLORS = ("black", "grey", "white", "brown")
# The texture of a pybullet_data mesh object that has none of its own (its colour then shows as it is).
NEUTRAL_MESH_TEXTURE = "proc/noise/grey/0"
# Small, flat objects that may be dropped onto another one.
STACKABLE = ("knife", "spoon", "fork", "toothbrush", "marker", "pencil", "sponge", "box", "lego_brick",
             "jenga_block", "spatula", "scissors")


@dataclass
class ObjectSpec:
    """One object instance.

    id: the scene object id (segmentation value (id+1)*16 + part index); category: key of ``CATEGORIES``;
    color: colour name of the object (its first part, and all parts unless ``accent_color``); accent_color:
    colour of the other parts or None; scale: size factor (1 = typical); shape_seed: seeds proportions;
    xy_m, yaw_rad: spawn pose on the table; texture: object texture name (grey tone) or None;
    size_word: "small"/"large" when that word distinguishes it from another instance of its category, else None;
    spawn_z_m: extra spawn height of the object's bottom above the table (set when it is dropped onto another
    object, which it then partly occludes), else 0; asset: id of a mesh asset of the scene's asset library
    (``lgdkit.scene.assets``; its look and shape replace the procedural ones, ``color`` is its own) or None.
    """

    id: int
    category: str
    color: str
    scale: float
    shape_seed: int
    xy_m: tuple
    yaw_rad: float
    accent_color: str | None = None
    texture: str | None = None
    size_word: str | None = None
    spawn_z_m: float = 0.0
    asset: str | None = None


@dataclass
class TableSpec:
    """The table: top at ``top_z`` (m), half sizes (m), flat colour (RGB 0..1), texture name or None."""

    half_x_m: float = 0.45
    half_y_m: float = 0.45
    top_z: float = 0.0
    rgb: tuple = (0.78, 0.72, 0.62)
    texture: str | None = None


@dataclass
class LightSpec:
    """TinyRenderer light: direction (towards the light), colour (near white), Phong coefficients, shadow."""

    direction: tuple = (0.3, 0.4, 1.0)
    color: tuple = (1.0, 1.0, 1.0)
    ambient: float = 0.6
    diffuse: float = 0.4
    specular: float = 0.1
    shadow: bool = True


@dataclass
class LooksSpec:
    """Camera-side effects applied after rendering (see ``camera.apply_looks``).

    exposure: multiplicative gain; gamma: tone curve exponent; blur_sigma_px: Gaussian blur (0 = none);
    noise_std: sensor noise std in 8-bit levels; jpeg_quality: 100 = no JPEG round trip;
    depth_noise_m: depth noise std (m); seed: seeds the noise.
    """

    exposure: float = 1.0
    gamma: float = 1.0
    blur_sigma_px: float = 0.0
    noise_std: float = 0.0
    jpeg_quality: int = 100
    depth_noise_m: float = 0.0
    seed: int = 0


@dataclass
class SceneSpec:
    """Everything needed to rebuild a scene exactly (JSON-able via ``to_dict`` / ``from_dict``)."""

    style: str
    objects: list = field(default_factory=list)
    table: TableSpec = field(default_factory=TableSpec)
    background_rgb: tuple = (0.35, 0.35, 0.35)
    background_texture: str | None = None
    light: LightSpec = field(default_factory=LightSpec)
    looks: LooksSpec = field(default_factory=LooksSpec)
    assets: str | None = None
    """Root of the asset library its objects' ``asset`` ids refer to (None: procedural objects only)."""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SceneSpec:
        return cls(
            style=d["style"],
            objects=[ObjectSpec(**{**o, "xy_m": tuple(o["xy_m"])}) for o in d["objects"]],
            table=TableSpec(**{**d["table"], "rgb": tuple(d["table"]["rgb"])}),
            background_rgb=tuple(d["background_rgb"]),
            background_texture=d.get("background_texture"),
            light=LightSpec(**{**d["light"], "direction": tuple(d["light"]["direction"]),
                               "color": tuple(d["light"]["color"])}),
            looks=LooksSpec(**d["looks"]),
            assets=d.get("assets"),
        )

    def object(self, object_id: int) -> ObjectSpec:
        for o in self.objects:
            if o.id == object_id:
                return o
        raise KeyError(object_id)


def assign_size_words(objects: Sequence[ObjectSpec]) -> None:
    """Set ``size_word`` on instances whose size tells them apart from the others of their category."""
    by_cat: dict[str, list[ObjectSpec]] = {}
    for o in objects:
        o.size_word = None
        by_cat.setdefault(o.category, []).append(o)
    for group in by_cat.values():
        if len(group) < 2:
            continue
        group = sorted(group, key=lambda o: o.scale)
        if group[1].scale / group[0].scale >= SIZE_WORD_RATIO:
            group[0].size_word = "small"
        if group[-1].scale / group[-2].scale >= SIZE_WORD_RATIO:
            group[-1].size_word = "large"


def _sample_looks(rng: np.random.Generator, style: str) -> tuple[LightSpec, LooksSpec]:
    if style == "plain":
        return LightSpec(), LooksSpec(seed=int(rng.integers(2**31)))
    az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(40), np.radians(85))
    direction = (float(np.cos(el) * np.cos(az)), float(np.cos(el) * np.sin(az)), float(np.sin(el)))
    tint = 1.0 - rng.uniform(0.0, 0.12, size=3)
    light = LightSpec(
        direction=direction,
        color=tuple(float(c) for c in tint / tint.max()),
        ambient=float(rng.uniform(0.5, 0.68)),
        diffuse=float(rng.uniform(0.3, 0.45)),
        specular=float(rng.uniform(0.0, 0.2)),
        shadow=bool(rng.random() < 0.6),
    )
    looks = LooksSpec(
        exposure=float(rng.uniform(0.88, 1.12)),
        gamma=float(rng.uniform(0.9, 1.1)),
        blur_sigma_px=float(0.0 if rng.random() < 0.5 else rng.uniform(0.3, 1.0)),
        noise_std=float(rng.uniform(0.0, 4.0)),
        jpeg_quality=int(100 if rng.random() < 0.3 else rng.integers(55, 96)),
        depth_noise_m=float(rng.uniform(0.0, 0.002)),
        seed=int(rng.integers(2**31)),
    )
    return light, looks


def _rects_overlap(a, b) -> bool:
    """Separating-axis test of two rectangles (centre xy, yaw, (half x, half y))."""
    axes, corners = [], []
    for c, yaw, (hx, hy) in (a, b):
        u, v = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        axes += [u, v]
        corners.append(np.array([c + sx * hx * u + sy * hy * v for sx in (-1, 1) for sy in (-1, 1)]))
    for ax in axes:
        pa, pb = corners[0] @ ax, corners[1] @ ax
        if pa.max() < pb.min() or pb.max() < pa.min():
            return False
    return True


def sample_scene_spec(
    rng: np.random.Generator,
    n_objects: tuple[int, int] = (1, 8),
    style: str = "randomized",
    categories: Sequence[str] | None = None,
    require_one_of: Sequence[str] | None = None,
    pair_prob: float = 0.6,
    stack_prob: float = 0.25,
    assets=None,
    asset_prob: float = 0.5,
) -> SceneSpec:
    """Sample a scene: ``n_objects`` (inclusive range) from ``categories`` (default all), placed without overlap.

    With probability ``pair_prob`` one category appears twice (another colour, or the same colour and a
    clearly different size), so prompts must use colour/size words. With probability ``stack_prob`` one more
    small object is dropped onto another (occlusion). ``require_one_of``: at least one object
    is of one of these categories (the generator uses it to guarantee a target of the requested split).
    ``assets`` (an ``AssetLibrary``): its categories join the pool, and an object of a category that has
    assets is one of them (with probability ``asset_prob`` where the procedural library has the category
    too). Without ``assets`` the rng draws are exactly those of a library without assets.
    """
    from lgdkit.scene.assets import scene_categories

    if style not in STYLES:
        raise InputError(f"Unknown scene style {style!r}; use one of {', '.join(STYLES)}.")
    library = scene_categories(assets)
    pool = list(categories) if categories is not None else list(library)
    unknown = [c for c in pool if c not in library]
    if unknown or not pool:
        raise InputError(f"Unknown or empty category list: {unknown or pool}.")
    n = int(rng.integers(n_objects[0], n_objects[1] + 1))
    cats: list[str] = []
    if require_one_of:
        cats.append(str(rng.choice(list(require_one_of))))
    while len(cats) < n:
        cats.append(str(rng.choice(pool)))
    scales = [float(rng.uniform(0.88, 1.12)) for _ in cats]
    cols = [str(rng.choice(colors.COLOR_NAMES)) for _ in cats]
    if n >= 2 and rng.random() < pair_prob:
        # Turn object 1 into a same-category distractor of object 0.
        cats[1] = cats[0]
        if rng.random() < 0.8:
            cols[1] = str(rng.choice([c for c in colors.COLOR_NAMES if c != cols[0]]))
        else:
            cols[1] = cols[0]
            scales[0], scales[1] = 0.8, float(rng.uniform(1.05, 1.2))
            if rng.random() < 0.5:
                scales[0], scales[1] = scales[1], scales[0]
    light, looks = _sample_looks(rng, style)
    randomized = style == "randomized"

    objects: list[ObjectSpec] = []
    placed: list[tuple] = []  # footprint rectangles (centre, yaw, half sizes) of the objects placed so far
    for cat, scale, col in zip(cats, scales, cols):
        seed = int(rng.integers(2**31))
        spec = library[cat]
        asset = None
        if assets is not None and cat in assets.by_category and (cat not in CATEGORIES or rng.random() < asset_prob):
            group = assets.by_category[cat]
            asset = group[int(rng.integers(len(group)))]
            col = asset.color
        if asset is not None:
            half = tuple(h * scale for h in asset.half_xy_m)
        elif spec.mesh:
            half = tuple(h * scale for h in spec.mesh_half_xy_m)
        else:
            half = footprint_half_xy(make_parts(cat, seed, scale))
        half = (half[0] + PLACEMENT_GAP_M / 2, half[1] + PLACEMENT_GAP_M / 2)
        for _ in range(40):
            xy = rng.uniform(-WORKSPACE_HALF_M, WORKSPACE_HALF_M, size=2)
            yaw = float(rng.uniform(-np.pi, np.pi))
            if not any(_rects_overlap((xy, yaw, half), other) for other in placed):
                break
        else:
            continue  # no room: the scene gets fewer objects
        placed.append((xy, yaw, half))
        accent = None
        if asset is None and len(spec.parts) > 1 and spec.mesh is None and rng.random() < 0.35:
            accent = str(rng.choice([c for c in ACCENT_COLORS if c != col]))
        texture = None
        if asset is None and randomized and rng.random() < 0.6:
            texture = sample_texture_name(rng, "grey", allow_data=False)
        objects.append(ObjectSpec(
            id=len(objects), category=cat, color=col, scale=scale, shape_seed=seed,
            xy_m=(float(xy[0]), float(xy[1])), yaw_rad=yaw,
            accent_color=accent, texture=texture, asset=asset.id if asset is not None else None,
        ))
    stackable = [c for c in STACKABLE if c in pool]
    under = [o for o in objects if o.asset is None and library[o.category].mesh is None
             and not library[o.category].lying]
    if stackable and under and len(objects) < n_objects[1] and rng.random() < stack_prob:
        base = under[int(rng.integers(len(under)))]
        cat = str(rng.choice(stackable))
        height = 2 * half_height(make_parts(base.category, base.shape_seed, base.scale))
        xy = np.array(base.xy_m) + rng.uniform(-0.02, 0.02, size=2)
        objects.append(ObjectSpec(
            id=len(objects), category=cat, color=str(rng.choice(colors.COLOR_NAMES)),
            scale=float(rng.uniform(0.88, 1.12)), shape_seed=int(rng.integers(2**31)),
            xy_m=(float(xy[0]), float(xy[1])), yaw_rad=float(rng.uniform(-np.pi, np.pi)),
            texture=sample_texture_name(rng, "grey", allow_data=False) if randomized and rng.random() < 0.6
            else None,
            spawn_z_m=float(height + 0.005),
        ))
    # An accent colour must not be the main colour of another instance of that category (ambiguity).
    for o in objects:
        if o.accent_color and any(q.category == o.category and q.color == o.accent_color for q in objects):
            o.accent_color = None
    assign_size_words(objects)

    if randomized:
        table = TableSpec(
            half_x_m=float(rng.uniform(0.3, 0.6)), half_y_m=float(rng.uniform(0.3, 0.6)),
            rgb=tuple(float(c) for c in rng.uniform(0.45, 1.0, size=3)),
            texture=sample_texture_name(rng, "color") if rng.random() < 0.8 else None,
        )
        bg_rgb = tuple(float(c) for c in rng.uniform(0.1, 0.9, size=3))
        bg_tex = sample_texture_name(rng, "color") if rng.random() < 0.7 else None
        if assets is not None and assets.surfaces:
            # Photographic wood, stone and fabric from the asset library for most tables and floors.
            if rng.random() < 0.8:
                table.texture = "asset/" + assets.surfaces[int(rng.integers(len(assets.surfaces)))]
            if rng.random() < 0.7:
                bg_tex = "asset/" + assets.surfaces[int(rng.integers(len(assets.surfaces)))]
    else:
        table, bg_rgb, bg_tex = TableSpec(), (0.35, 0.35, 0.35), None
    return SceneSpec(style=style, objects=objects, table=table, background_rgb=bg_rgb,
                     background_texture=bg_tex, light=light, looks=looks,
                     assets=str(assets.root) if assets is not None else None)


@dataclass
class BuiltScene:
    """A scene built in a client: pybullet body ids and the part <-> link mapping.

    body_of: object id -> body unique id; object_of_body: the inverse; table_body, floor_body: static bodies.
    Part index ``k`` of an object is link ``k - 1`` of its body (part 0 is the base link, index -1).
    """

    spec: SceneSpec
    body_of: dict
    object_of_body: dict
    table_body: int
    floor_body: int

    @staticmethod
    def link_of_part(part_index: int) -> int:
        return part_index - 1

    @staticmethod
    def part_of_link(link_index: int) -> int:
        return link_index + 1

    def object_pose(self, client, object_id: int) -> list[float]:
        """``[x, y, z, qx, qy, qz, qw]`` of the object's frame (its bounding-box centre) in the world frame."""
        pos, orn = client.getBasePositionAndOrientation(self.body_of[object_id])
        return [float(v) for v in (*pos, *orn)]


_SHAPES = {"box": 3, "cyl": 4, "sphere": 2}  # pybullet GEOM_BOX, GEOM_CYLINDER, GEOM_SPHERE


def _shape_arrays(client, prims, rgba):
    kw = dict(
        shapeTypes=[_SHAPES[p.shape] for p in prims],
        halfExtents=[list(p.dims) if p.shape == "box" else [0, 0, 0] for p in prims],
        radii=[p.dims[0] if p.shape != "box" else 0.0 for p in prims],
        lengths=[p.dims[1] if p.shape == "cyl" else 0.0 for p in prims],
    )
    orns = [rpy_to_quat_xyzw(p.rpy).tolist() for p in prims]
    poss = [list(p.pos) for p in prims]
    col = client.createCollisionShapeArray(**kw, collisionFramePositions=poss, collisionFrameOrientations=orns)
    vis = client.createVisualShapeArray(**kw, visualFramePositions=poss, visualFrameOrientations=orns,
                                        rgbaColors=[rgba] * len(prims))
    return col, vis


def _static_box(client, half, pos, rgb, texture, assets_root=None):
    import pybullet as p

    col = client.createCollisionShape(p.GEOM_BOX, halfExtents=half)
    vis = client.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[*rgb, 1.0])
    body = client.createMultiBody(0.0, col, vis, pos)
    if texture:
        client.changeVisualShape(body, -1, textureUniqueId=load_texture(client, texture, assets_root),
                                 rgbaColor=[1, 1, 1, 1])
    return body


def _build_asset(client, asset, o: ObjectSpec, top_z: float) -> int:
    """A mesh asset as one rigid body (one link: part 0), its own texture, resting on the table."""
    import pybullet as p

    s = [o.scale] * 3
    col = client.createCollisionShape(p.GEOM_MESH, fileName=str(asset.collision), meshScale=s)
    vis = client.createVisualShape(p.GEOM_MESH, fileName=str(asset.visual), meshScale=s)
    z = top_z + asset.size_m[2] * o.scale / 2.0 + DROP_HEIGHT_M + o.spawn_z_m
    body = client.createMultiBody(max(asset.mass_kg * o.scale**3, MIN_PART_MASS_KG), col, vis,
                                  [o.xy_m[0], o.xy_m[1], z], rpy_to_quat_xyzw((0.0, 0.0, o.yaw_rad)).tolist())
    client.changeVisualShape(body, -1, textureUniqueId=client.loadTexture(str(asset.texture)),
                             rgbaColor=[1, 1, 1, 1])
    client.changeDynamics(body, -1, lateralFriction=asset.friction, rollingFriction=0.001, spinningFriction=0.002)
    return body


def build_scene(client, spec: SceneSpec) -> BuiltScene:
    """Add the table, background and objects of ``spec`` to ``client`` (objects just above their rest pose).

    Call ``settle`` afterwards. The client is not reset (the caller decides; e.g. ``client.resetSimulation()``).
    """
    import pybullet as p
    import pybullet_data

    client.setGravity(0, 0, -9.81)
    t = spec.table
    table = _static_box(client, [t.half_x_m, t.half_y_m, 0.02], [0, 0, t.top_z - 0.02], t.rgb, t.texture,
                        spec.assets)
    client.changeDynamics(table, -1, lateralFriction=0.9, rollingFriction=0.001, spinningFriction=0.001)
    floor = _static_box(client, [2.0, 2.0, 0.01], [0, 0, t.top_z - 0.76], spec.background_rgb,
                        spec.background_texture, spec.assets)
    from lgdkit.scene.assets import load_assets, scene_categories

    library = load_assets(spec.assets) if spec.assets else None
    categories = scene_categories(library)
    body_of: dict[int, int] = {}
    for o in spec.objects:
        cat = categories[o.category]
        if o.asset is not None:
            if library is None or o.asset not in library.by_id:
                raise InputError(f"scene object {o.id} names asset {o.asset!r}, which its asset library "
                                 f"({spec.assets}) does not hold.")
            body_of[o.id] = _build_asset(client, library.by_id[o.asset], o, t.top_z)
            continue
        main = colors.rgba(o.color)
        accent = colors.rgba(o.accent_color) if o.accent_color else main
        tex = load_texture(client, o.texture) if o.texture else -1
        orn = rpy_to_quat_xyzw((0.0, 0.0, o.yaw_rad)).tolist()
        if cat.mesh:
            path = f"{pybullet_data.getDataPath()}/{cat.mesh}"
            body = client.loadURDF(path, [o.xy_m[0], o.xy_m[1], t.top_z + 0.05 * o.scale], orn,
                                   globalScaling=cat.mesh_scale * o.scale)
            lo, _ = client.getAABB(body)
            pos, _ = client.getBasePositionAndOrientation(body)
            client.resetBasePositionAndOrientation(
                body, [pos[0], pos[1], pos[2] - lo[2] + t.top_z + DROP_HEIGHT_M + o.spawn_z_m], orn)
            # Replace the mesh's own texture by a neutral one, so the colour word holds.
            white = load_texture(client, o.texture or NEUTRAL_MESH_TEXTURE)
            client.changeVisualShape(body, -1, textureUniqueId=white, rgbaColor=main)
            links = [-1]
        else:
            parts = make_parts(o.category, o.shape_seed, o.scale)
            shapes = [_shape_arrays(client, part.prims, main if k == 0 else accent)
                      for k, part in enumerate(parts)]
            masses = [max(cat.density * sum(pr.volume_m3() for pr in part.prims), MIN_PART_MASS_KG) for part in parts]
            z = t.top_z + half_height(parts) + DROP_HEIGHT_M + o.spawn_z_m
            n = len(parts) - 1
            body = client.createMultiBody(
                baseMass=masses[0], baseCollisionShapeIndex=shapes[0][0], baseVisualShapeIndex=shapes[0][1],
                basePosition=[o.xy_m[0], o.xy_m[1], z], baseOrientation=orn,
                linkMasses=masses[1:], linkCollisionShapeIndices=[s[0] for s in shapes[1:]],
                linkVisualShapeIndices=[s[1] for s in shapes[1:]], linkPositions=[[0, 0, 0]] * n,
                linkOrientations=[[0, 0, 0, 1]] * n, linkInertialFramePositions=[[0, 0, 0]] * n,
                linkInertialFrameOrientations=[[0, 0, 0, 1]] * n, linkParentIndices=[0] * n,
                linkJointTypes=[p.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n,
            )
            links = list(range(-1, n))
            if tex >= 0:
                for k, link in enumerate(links):
                    client.changeVisualShape(body, link, textureUniqueId=tex, rgbaColor=main if k == 0 else accent)
        for link in links:
            client.changeDynamics(body, link, lateralFriction=0.9,
                                  rollingFriction=0.002 if cat.lying else 0.0005, spinningFriction=0.002)
        body_of[o.id] = body
    return BuiltScene(spec=spec, body_of=body_of, object_of_body={b: i for i, b in body_of.items()},
                      table_body=table, floor_body=floor)


def settle(client, built: BuiltScene, max_steps: int = 240, check_every: int = 24,
           lin_tol_m_s: float = 0.01, ang_tol_rad_s: float = 0.15) -> int:
    """Step physics until every object rests (velocity below the tolerances) or ``max_steps``; returns steps.

    Objects that fell off the table are removed from the client and from ``built`` (and its spec).
    """
    steps = 0
    bodies = list(built.body_of.values())
    while steps < max_steps:
        for _ in range(check_every):
            client.stepSimulation()
        steps += check_every
        moving = False
        for b in bodies:
            lin, ang = client.getBaseVelocity(b)
            if np.linalg.norm(lin) > lin_tol_m_s or np.linalg.norm(ang) > ang_tol_rad_s:
                moving = True
                break
        if not moving:
            break
    top = built.spec.table.top_z
    fallen = [i for i, b in built.body_of.items() if client.getBasePositionAndOrientation(b)[0][2] < top - 0.01]
    for i in fallen:
        client.removeBody(built.body_of.pop(i))
    if fallen:
        built.object_of_body = {b: i for i, b in built.body_of.items()}
        built.spec.objects = [o for o in built.spec.objects if o.id not in fallen]
        assign_size_words(built.spec.objects)
    return steps
