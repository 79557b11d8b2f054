"""The RGB-D camera: intrinsics/extrinsics, rendering with pybullet's TinyRenderer, camera-side effects.

Pixel convention (as ``lgdkit.geometry``): continuous coordinates, the image covers [0, W] x [0, H] and
pixel (i, j) is the unit square centred on (i + 0.5, j + 0.5); the principal point of a W x H image rendered
by OpenGL is therefore (W / 2, H / 2). ``T_world_camera`` maps OpenCV camera coordinates
(x right, y down, z forward) to the world frame.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import numpy as np

from lgdkit.scene.builder import BuiltScene, LightSpec, LooksSpec


@dataclass
class CameraSpec:
    """A pinhole camera. K: 3x3 intrinsics (pixels); T_world_camera: 4x4 (OpenCV camera frame);
    width, height: pixels; near, far: clipping planes (m)."""

    K: np.ndarray
    T_world_camera: np.ndarray
    width: int
    height: int
    near: float = 0.05
    far: float = 3.0

    @property
    def fov_y_deg(self) -> float:
        return float(np.degrees(2.0 * np.arctan((self.height / 2.0) / self.K[1, 1])))

    def to_dict(self) -> dict:
        return {"K": self.K.tolist(), "T_world_camera": self.T_world_camera.tolist(), "width": self.width,
                "height": self.height, "near": self.near, "far": self.far}

    @classmethod
    def from_dict(cls, d: dict) -> CameraSpec:
        return cls(np.asarray(d["K"], float), np.asarray(d["T_world_camera"], float), int(d["width"]),
                   int(d["height"]), float(d.get("near", 0.05)), float(d.get("far", 3.0)))

    def pixels_per_metre(self, depth_m: float) -> float:
        """Image scale of a length lying parallel to the image plane at ``depth_m``."""
        return float(self.K[1, 1] / max(depth_m, 1e-6))


def intrinsics(width: int, height: int, fov_y_deg: float) -> np.ndarray:
    """K for a vertical field of view (square pixels, principal point at the image centre)."""
    f = (height / 2.0) / np.tan(np.radians(fov_y_deg) / 2.0)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def look_at(eye, target, up_hint) -> np.ndarray:
    """T_world_camera (OpenCV frame) of a camera at ``eye`` looking at ``target``; image-up towards ``up_hint``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    y = -np.asarray(up_hint, float)
    y = y - z * (y @ z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def sample_camera(rng: np.random.Generator, size: int | tuple[int, int] = 224, style: str = "randomized",
                  table_top_z: float = 0.0, max_tilt_deg: float = 25.0,
                  dist_m: tuple[float, float] = (0.38, 0.58)) -> CameraSpec:
    """A camera looking down at the workspace; ``randomized`` jitters distance to the table (``dist_m``), tilt
    (0 to ``max_tilt_deg`` from straight down), azimuth, roll and fov."""
    w, h = (size, size) if isinstance(size, int) else size
    if style == "plain":
        dist, tilt, az, roll, fov = 0.48, 0.0, 0.0, 0.0, 50.0
        target = np.array([0.0, 0.0, table_top_z])
    else:
        dist = rng.uniform(*dist_m)
        tilt = np.radians(rng.uniform(0.0, max_tilt_deg))
        az, roll = rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)
        fov = rng.uniform(44.0, 56.0)
        target = np.array([*rng.uniform(-0.03, 0.03, size=2), table_top_z])
    eye = target + dist * np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)])
    # Image-up hint: horizontal direction ``roll`` (for a tilted camera, keep the table's far side up).
    up = np.array([np.cos(roll), np.sin(roll), 0.0]) if tilt < 1e-3 else np.array([-np.cos(az), -np.sin(az), 0.0])
    return CameraSpec(intrinsics(w, h, fov), look_at(eye, target, up), w, h)


def _gl_matrices(camera: CameraSpec) -> tuple[list, list]:
    T_world_gl = camera.T_world_camera @ np.diag([1.0, -1.0, -1.0, 1.0])
    view = np.linalg.inv(T_world_gl)
    n, f = camera.near, camera.far
    w, h = camera.width, camera.height
    fx, fy = camera.K[0, 0], camera.K[1, 1]
    proj = np.array([
        [2 * fx / w, 0, 0, 0],
        [0, 2 * fy / h, 0, 0],
        [0, 0, -(f + n) / (f - n), -2 * f * n / (f - n)],
        [0, 0, -1, 0],
    ])
    return view.T.flatten().tolist(), proj.T.flatten().tolist()


RENDERERS = ("tiny", "egl", "mitsuba")
"""The data engine's renderers: pybullet's TinyRenderer (CPU rasteriser, the default), pybullet's OpenGL
renderer through its EGL plugin (Mesa's llvmpipe without a GPU) and Mitsuba 3's path tracer for RGB
(``lgdkit.scene.pathtracer``; depth and segmentation then stay TinyRenderer's)."""


def egl_client():
    """A new pybullet client that renders with pybullet's OpenGL renderer through its EGL plugin.

    Open one per scene: the plugin draws only the visual shapes created after it was loaded, keeps a reset
    client's previous textures under the ids ``loadTexture`` hands out again (a scene would show the last
    scene's table), and crashes the process when unloaded and loaded again in one client.
    """
    import importlib.util

    from lgdkit.bullet import new_client, quiet_fds
    from lgdkit.errors import NotAvailableError

    found = importlib.util.find_spec("eglRenderer")  # pybullet's Linux wheels ship it
    if found is None:
        raise NotAvailableError("this pybullet has no EGL renderer plugin (eglRenderer); use --renderer tiny.")
    client = new_client()
    with quiet_fds():  # the plugin prints its OpenGL driver's name on stdout
        plugin = client.loadPlugin(found.origin, "_eglRendererPlugin")
    if plugin < 0:
        client.disconnect()
        raise NotAvailableError("pybullet's EGL renderer plugin did not load (no EGL/OpenGL driver here); "
                                "use --renderer tiny.")
    client._lgdkit_egl_plugin = plugin
    return client


def render(client, camera: CameraSpec, built: BuiltScene | None = None, light: LightSpec | None = None):
    """Render RGB, depth and segmentation (with the OpenGL renderer in a client of ``egl_client``, else
    TinyRenderer).

    Returns ``rgb uint8 [H, W, 3]``, ``depth float32 [H, W]`` (metres along the optical axis) and
    ``seg uint16 [H, W]``: 0 = no object, else (object_id + 1) * 16 + part_index for objects of ``built``
    (without ``built``, seg is all zeros).
    """
    import pybullet as p

    from lgdkit.bullet import quiet_fds

    view, proj = _gl_matrices(camera)
    if light is None:
        light = built.spec.light if built is not None else LightSpec()
    egl = getattr(client, "_lgdkit_egl_plugin", None) is not None
    with quiet_fds() if egl else contextlib.nullcontext():  # the EGL plugin prints its driver's name
        _, _, rgba, zbuf, raw = client.getCameraImage(
            camera.width, camera.height, view, proj,
            lightDirection=list(light.direction), lightColor=list(light.color), lightDistance=2.0,
            shadow=int(light.shadow), lightAmbientCoeff=light.ambient, lightDiffuseCoeff=light.diffuse,
            lightSpecularCoeff=light.specular, flags=p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
            renderer=p.ER_BULLET_HARDWARE_OPENGL if egl else p.ER_TINY_RENDERER,
        )
    H, W = camera.height, camera.width
    rgb = np.asarray(rgba, np.uint8).reshape(H, W, 4)[:, :, :3].copy()
    z = np.asarray(zbuf, np.float32).reshape(H, W)
    n, f = camera.near, camera.far
    depth = (f * n / (f - (f - n) * z)).astype(np.float32)
    raw = np.asarray(raw, np.int64).reshape(H, W)
    seg = np.zeros((H, W), np.uint16)
    if built is not None:
        valid = raw >= 0
        body = np.where(valid, raw & 0xFFFFFF, -1)
        part = np.where(valid, raw >> 24, 0)
        for b, oid in built.object_of_body.items():
            m = body == b
            seg[m] = ((oid + 1) * 16 + part[m]).astype(np.uint16)
    return rgb, depth, seg


def apply_looks(rgb: np.ndarray, depth: np.ndarray | None, looks: LooksSpec):
    """Exposure, gamma, blur, sensor noise and JPEG artefacts on RGB; Gaussian noise on depth.

    Deterministic for ``looks.seed``. Returns ``(rgb uint8 [H, W, 3], depth float32 [H, W] or None)``.
    """
    import cv2

    rng = np.random.default_rng(looks.seed)
    img = rgb.astype(np.float32) / 255.0
    img = np.clip(img * looks.exposure, 0.0, 1.0) ** looks.gamma
    if looks.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), looks.blur_sigma_px)
    img = img * 255.0 + rng.normal(0.0, looks.noise_std, size=img.shape).astype(np.float32)
    out = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    if looks.jpeg_quality < 100:
        ok, buf = cv2.imencode(".jpg", out[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(looks.jpeg_quality)])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[:, :, ::-1].copy()
    if depth is not None and looks.depth_noise_m > 0:
        depth = (depth + rng.normal(0.0, looks.depth_noise_m, size=depth.shape)).astype(np.float32)
    return out, depth


def project(camera: CameraSpec, points_world: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``[N, 2]`` (u, v) of world points ``[N, 3]``."""
    T_camera_world = np.linalg.inv(camera.T_world_camera)
    pts = np.asarray(points_world, float).reshape(-1, 3)
    pc = pts @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    uv = pc[:, :2] / pc[:, 2:3]
    return uv * np.array([camera.K[0, 0], camera.K[1, 1]]) + camera.K[:2, 2]
