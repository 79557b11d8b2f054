"""Re-render a built pybullet scene with Mitsuba 3's path tracer (the ``mitsuba`` renderer of the data engine).

The scene is read back from the pybullet client, so the picture is of the same scene: every visual shape of
every body (``getVisualShapeData``: box, cylinder, sphere, capsule or mesh; its dimensions or mesh file and
scale, its local frame and colour) at its body's current pose, with the texture the builder applied (named
by the scene spec: the table's and floor's surface photo, an object's procedural texture, a mesh asset's own
texture), multiplied by the shape's colour as pybullet's renderers do. The camera is lgdkit's ``CameraSpec``
(the same intrinsics, pose and clipping planes as ``camera.render``, so the picture is pixel-aligned with
pybullet's depth and segmentation, which the data engine keeps). What the path tracer adds: a rough-plastic
BSDF per object, an area key light along the scene's light direction, 0-2 point fill lights and a tinted
environment, all drawn from the scene's own seed, and soft shadows and interreflections.

Mitsuba is an optional extra (``pip install 'lgdkit[render]'``). The ``scalar_rgb`` variant is used: it
needs nothing else (the faster ``llvm_ad_rgb`` needs a working LLVM >= 15, and aborts the process with
Debian's LLVM 15). Deterministic: the same scene and seed give the same image.
"""

from __future__ import annotations

import numpy as np

from lgdkit.errors import NotAvailableError
from lgdkit.se3 import pose_matrix as _pose

MITSUBA_VARIANT = "scalar_rgb"
SPP = 16
"""Samples per pixel: about 1.3 CPU seconds per 224-px scene at 16 (docs/benchmarks.md section 8); grain
stays visible."""
MAX_DEPTH = 4
"""Path length: direct light and two bounces (the table's colour bleeding onto objects)."""
SURFACE_TILE_M = 0.5
"""A photographic surface texture (256 px) covers this many metres of the table or floor."""
_GEOM_SPHERE, _GEOM_BOX, _GEOM_CYLINDER, _GEOM_MESH, _GEOM_CAPSULE = 2, 3, 4, 5, 7
_MESH_FILES: dict = {}
_TEXTURE_CACHE: dict = {}
_TEXTURE_CACHE_MAX = 64


MISSING = "--renderer mitsuba needs Mitsuba 3: pip install 'lgdkit[render]' (or use --renderer tiny)."


def import_mitsuba():
    """The ``mitsuba`` module with lgdkit's variant set, or NotAvailableError saying how to install it."""
    try:
        import mitsuba as mi
    except ImportError:
        raise NotAvailableError(MISSING) from None
    if mi.variant() != MITSUBA_VARIANT:
        mi.set_variant(MITSUBA_VARIANT)
    return mi


def version() -> str:
    """What renders the images, for a dataset's info.json (a resume with another version is refused), or
    NotAvailableError. Found without importing Mitsuba: its thread pool must not be forked into workers."""
    import importlib.metadata
    import importlib.util

    try:
        found = importlib.util.find_spec("mitsuba") is not None
    except ValueError:  # a module set to None in sys.modules: it cannot be imported
        found = False
    if not found:
        raise NotAvailableError(MISSING)
    return f"mitsuba {importlib.metadata.version('mitsuba')} {MITSUBA_VARIANT} spp {SPP} depth {MAX_DEPTH}"


def _link_frames(client, body: int) -> dict:
    """World pose of every link's own frame (the frame pybullet's visual frames are given in)."""
    pos, orn = client.getBasePositionAndOrientation(body)  # the base's inertial frame
    info = client.getDynamicsInfo(body, -1)
    frames = {-1: _pose(pos, orn) @ np.linalg.inv(_pose(info[3], info[4]))}
    for link in range(client.getNumJoints(body)):
        state = client.getLinkState(body, link, computeForwardKinematics=True)
        frames[link] = _pose(state[4], state[5])
    return frames


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _linear_to_srgb(c: np.ndarray) -> np.ndarray:
    c = np.clip(c, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def _texture(mi, path, rgb) -> dict:
    """A bitmap texture of ``path`` (sRGB image) times ``rgb`` (pybullet's colour), as pybullet shows it."""
    key = (str(path), tuple(round(float(c), 4) for c in rgb))
    bitmap = _TEXTURE_CACHE.get(key)
    if bitmap is None:
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise NotAvailableError(f"cannot read the texture image {path}.")
        srgb = img[:, :, ::-1].astype(np.float32) / 255.0 * np.asarray(rgb, np.float32)
        bitmap = mi.Bitmap(_srgb_to_linear(srgb).astype(np.float32))
        if len(_TEXTURE_CACHE) >= _TEXTURE_CACHE_MAX:
            _TEXTURE_CACHE.pop(next(iter(_TEXTURE_CACHE)))
        _TEXTURE_CACHE[key] = bitmap
    return {"type": "bitmap", "bitmap": bitmap, "raw": True, "filter_type": "bilinear"}


def mesh_file(path: str) -> str:
    """An OBJ file Mitsuba loads for ``path``: the file itself, or a cached copy whose zero-length vertex
    normals (written for degenerate faces by some exporters; Mitsuba refuses the whole mesh for one) are
    replaced by +z, harmless on a face of no area."""
    if path in _MESH_FILES:
        return _MESH_FILES[path]
    import hashlib
    import os
    from pathlib import Path

    from lgdkit.cache import cache_root

    out = path
    if path.lower().endswith(".obj"):
        lines = Path(path).read_text(errors="replace").splitlines(keepends=True)
        bad = False
        for k, line in enumerate(lines):
            if line.startswith("vn "):
                n = np.array([float(v) for v in line.split()[1:4]])
                if not np.isfinite(n).all() or np.linalg.norm(n) < 1e-8:
                    lines[k], bad = "vn 0 0 1\n", True
        if bad:
            st = os.stat(path)
            key = hashlib.sha1(f"{os.path.abspath(path)}|{st.st_size}|{st.st_mtime_ns}".encode()).hexdigest()[:16]
            target = cache_root() / "mitsuba-meshes" / f"{key}.obj"
            if not target.exists():
                target.parent.mkdir(parents=True, exist_ok=True)
                tmp = target.with_suffix(f".{os.getpid()}.tmp")
                tmp.write_text("".join(lines))
                os.replace(tmp, target)  # atomic: workers may race to write it
            out = str(target)
    _MESH_FILES[path] = out
    return out


def _textures_of_bodies(built) -> dict:
    """body id -> texture image path (or None) the builder applied, from the scene spec."""
    from lgdkit.scene.assets import load_assets, spec_categories
    from lgdkit.scene.builder import NEUTRAL_MESH_TEXTURE
    from lgdkit.scene.textures import texture_file

    spec = built.spec
    out = {}
    for body, name in ((built.table_body, spec.table.texture), (built.floor_body, spec.background_texture)):
        out[body] = texture_file(name, spec.assets) if name else None
    library = load_assets(spec.assets) if spec.assets else None
    categories = spec_categories(spec)
    for o in spec.objects:
        body = built.body_of.get(o.id)
        if body is None:
            continue
        if o.asset is not None:
            out[body] = library.by_id[o.asset].texture
        elif o.texture or categories[o.category].mesh:
            out[body] = texture_file(o.texture or NEUTRAL_MESH_TEXTURE)
        else:
            out[body] = None
    return out


def _bsdf(rng: np.random.Generator, albedo, surface: bool) -> dict:
    """Rough plastic: a diffuse base under a GGX-rough clear coat (varnished wood, painted or plastic goods)."""
    alpha = float(rng.uniform(0.15, 0.5) if surface else rng.uniform(0.06, 0.35))
    return {"type": "twosided", "bsdf": {"type": "roughplastic", "distribution": "ggx", "alpha": alpha,
                                         "int_ior": 1.49, "diffuse_reflectance": albedo}}


def _shapes(mi, client, built, rng) -> dict:
    """Mitsuba shapes of every visual shape of every body in ``client``."""
    import pybullet as p

    T = mi.ScalarTransform4f
    textures = _textures_of_bodies(built)
    statics = {built.table_body, built.floor_body}
    shapes = {}
    for k in range(client.getNumBodies()):
        body = client.getBodyUniqueId(k)
        frames = _link_frames(client, body)
        for j, vis in enumerate(client.getVisualShapeData(body)):
            _, link, geom, dims, mesh_path, local_pos, local_orn, rgba = vis[:8]
            if rgba[3] <= 0.0:
                continue
            T_world_shape = frames[link] @ _pose(local_pos, local_orn)
            tex_path = textures.get(body)
            if tex_path is not None:
                albedo = _texture(mi, tex_path, rgba[:3])
            else:
                albedo = {"type": "rgb", "value": [float(c) for c in _srgb_to_linear(np.asarray(rgba[:3]))]}
            if body in statics and tex_path is not None and geom == _GEOM_BOX:
                # Photo surfaces keep their physical scale instead of stretching over the whole top.
                albedo["to_uv"] = T().scale([dims[0] / SURFACE_TILE_M, dims[1] / SURFACE_TILE_M, 1.0])
            bsdf = _bsdf(rng, albedo, body in statics)
            name = f"b{body}_l{link}_{j}"
            M = T_world_shape
            if geom == _GEOM_BOX:
                shapes[name] = {"type": "cube", "bsdf": bsdf,
                                "to_world": T((M @ np.diag([*(np.asarray(dims) / 2.0), 1.0])).tolist())}
            elif geom == _GEOM_SPHERE:
                shapes[name] = {"type": "sphere", "bsdf": bsdf, "center": M[:3, 3].tolist(), "radius": float(dims[0])}
            elif geom in (_GEOM_CYLINDER, _GEOM_CAPSULE):
                length, radius = float(dims[0]), float(dims[1])
                ends = [M @ np.array([0.0, 0.0, s * length / 2.0, 1.0]) for s in (-1.0, 1.0)]
                shapes[name] = {"type": "cylinder", "bsdf": bsdf, "p0": ends[0][:3].tolist(),
                                "p1": ends[1][:3].tolist(), "radius": radius}
                for s, end in zip(("lo", "hi"), ends):
                    if geom == _GEOM_CAPSULE:
                        shapes[f"{name}_{s}"] = {"type": "sphere", "bsdf": bsdf, "center": end[:3].tolist(),
                                                 "radius": radius}
                    else:  # mitsuba's cylinder is open: close it with two disks
                        cap = M.copy()
                        cap[:3, 3] = end[:3]
                        shapes[f"{name}_{s}"] = {"type": "disk", "bsdf": bsdf,
                                                 "to_world": T((cap @ np.diag([radius, radius, 1.0, 1.0])).tolist())}
            elif geom == _GEOM_MESH:
                path = mesh_path.decode() if isinstance(mesh_path, bytes) else str(mesh_path)
                kind = path.rsplit(".", 1)[-1].lower()
                if kind not in ("obj", "ply"):
                    raise NotAvailableError(f"the mitsuba renderer reads OBJ and PLY meshes, not {path}.")
                shapes[name] = {"type": kind, "filename": mesh_file(path), "bsdf": bsdf,
                                "to_world": T((M @ np.diag([*dims, 1.0])).tolist())}
            elif geom != p.GEOM_PLANE:
                raise NotAvailableError(f"the mitsuba renderer cannot draw pybullet geometry type {geom}.")
    return shapes


def _lights(mi, built, rng: np.random.Generator) -> dict:
    """An area key light along the scene's light direction, 0-2 point fills and a tinted environment.

    Intensities are set by the irradiance they give the table centre, in units of pi (irradiance pi * e on a
    white matte surface facing the light shows radiance e; the environment's radiance e gives it e too)."""
    light = built.spec.light
    top = np.array([0.0, 0.0, built.spec.table.top_z])
    T = mi.ScalarTransform4f
    tint = np.asarray(light.color, float) * (1.0 - rng.uniform(0.0, 0.15, size=3))
    tint /= tint.max()
    d = np.asarray(light.direction, float)
    d /= np.linalg.norm(d)
    dist = float(rng.uniform(1.2, 2.0))
    side = float(rng.uniform(0.25, 0.9))  # larger: softer shadows
    key = float(rng.uniform(0.55, 0.85))
    eye = top + dist * d
    out = {"key": {"type": "rectangle",
                   "to_world": T().look_at(origin=eye.tolist(), target=top.tolist(),
                                           up=[0.0, 0.0, 1.0] if abs(d[2]) < 0.99 else [1.0, 0.0, 0.0])
                   @ T().scale([side / 2.0, side / 2.0, 1.0]),
                   "emitter": {"type": "area", "radiance": {"type": "rgb", "value": (
                       tint * key * np.pi * dist**2 / side**2).tolist()}}}}
    for i in range(int(rng.integers(0, 3))):
        az, el = rng.uniform(0, 2 * np.pi), rng.uniform(np.radians(25), np.radians(75))
        r = float(rng.uniform(0.8, 1.5))
        pos = top + r * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        fill_tint = 1.0 - rng.uniform(0.0, 0.2, size=3)
        out[f"fill{i}"] = {"type": "point", "position": pos.tolist(), "intensity": {
            "type": "rgb", "value": (fill_tint / fill_tint.max() * rng.uniform(0.05, 0.2) * np.pi * r**2).tolist()}}
    sky = 1.0 - rng.uniform(0.0, 0.25, size=3)
    out["environment"] = {"type": "constant", "radiance": {
        "type": "rgb", "value": (sky / sky.max() * rng.uniform(0.15, 0.35)).tolist()}}
    return out


def scene_dict(client, camera, built, seed: int, spp: int = SPP) -> dict:
    """The Mitsuba scene description of the scene built in ``client``, seen by ``camera`` (``CameraSpec``);
    BSDF parameters and lights drawn from ``seed``."""
    mi = import_mitsuba()
    K = camera.K
    if not (np.isclose(K[0, 0], K[1, 1]) and np.isclose(K[0, 2], camera.width / 2.0)
            and np.isclose(K[1, 2], camera.height / 2.0)):
        raise ValueError("the mitsuba renderer takes square pixels and a centred principal point")
    rng = np.random.default_rng([int(seed), 0x4D49])
    # Mitsuba's camera frame is x left, y up, z forward; OpenCV's is x right, y down, z forward.
    T_world_mitsuba = camera.T_world_camera @ np.diag([-1.0, -1.0, 1.0, 1.0])
    scene = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": MAX_DEPTH},
        "sensor": {
            "type": "perspective", "fov": camera.fov_y_deg, "fov_axis": "y",
            "near_clip": float(camera.near), "far_clip": float(camera.far),
            "to_world": mi.ScalarTransform4f(T_world_mitsuba.tolist()),
            "sampler": {"type": "independent", "sample_count": int(spp)},
            "film": {"type": "hdrfilm", "width": int(camera.width), "height": int(camera.height),
                     "rfilter": {"type": "box"}, "pixel_format": "rgb"},
        },
    }
    scene.update(_shapes(mi, client, built, rng))
    scene.update(_lights(mi, built, rng))
    return scene


def render_rgb(client, camera, built, seed: int, spp: int = SPP) -> np.ndarray:
    """``uint8 [H, W, 3]`` sRGB image of the scene built in ``client`` (see the module docstring)."""
    mi = import_mitsuba()
    scene = mi.load_dict(scene_dict(client, camera, built, seed, spp))
    linear = np.asarray(mi.render(scene, seed=int(seed) % 2**32, spp=int(spp)), np.float32)
    return np.clip(_linear_to_srgb(linear) * 255.0 + 0.5, 0, 255).astype(np.uint8)
