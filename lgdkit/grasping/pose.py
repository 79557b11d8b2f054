"""Pure geometry of a grasp: image rectangle + depth + ``K`` + ``T_base_camera`` -> 6-DoF top-down grasp.

No robot, no simulator: arrays in, arrays out. The rectangle follows docs/architecture.md (pixels, ``theta``
counter-clockwise on screen); pixel coordinates are continuous (pixel i's centre at i + 0.5); the grasp is
``T_base_tcp`` in the robot's base frame (z = approach, pointing down; x = closing axis).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lgdkit.errors import UnreachableError

GRASP_DEPTH_M = 0.025
"""How far below the object's top the pad centres go (at most half the object's height)."""
OPEN_MARGIN_M = 0.012
"""Opening beyond the object's width at the grasp, each side together."""
FINGERTIP_BELOW_TCP_M = 0.010
"""The pads' tips are this far below the tool-centre point (robots/iiwa_2f85.urdf)."""
PAD_WIDTH_M = 0.022
PAD_THICKNESS_M = 0.010
"""Pad size across the closing axis and along it (robots/iiwa_2f85.urdf)."""
PALM_LENGTH_M = 0.11
PALM_WIDTH_M = 0.06
"""The palm's footprint along the closing axis and across it (robots/iiwa_2f85.urdf, ``gripper_base``)."""
PALM_ABOVE_TIPS_M = 0.055
"""The palm's underside is this far above the pads' tips (the fingers' length, robots/iiwa_2f85.urdf)."""
JAW_COLLISION_MARGIN_M = 0.004
"""Seen points more than this above a pad's tips, or less than this below the palm's underside, inside its
footprint mean it would land on them."""
TABLE_CLEARANCE_M = 0.0007
"""The pad tips stay this far above the table top."""
MIN_OBJECT_HEIGHT_M = 0.006
"""A rectangle whose central depth is less than this above the table has nothing between the jaws."""


@dataclass
class GraspPose:
    """A top-down grasp in the robot base frame: ``T_base_tcp`` (z = approach, pointing down; x = closing
    axis), the opening ``width_m`` the object needs, and the image rectangle ``rect`` [6] it came from."""

    T_base_tcp: np.ndarray
    width_m: float
    rect: np.ndarray
    top_z_m: float


def _backproject(uv: np.ndarray, z: np.ndarray, K: np.ndarray, dist=None) -> np.ndarray:
    """Camera-frame points [N, 3] of continuous pixel coordinates [N, 2] (pixel i's centre at i + 0.5) at
    depths [N]. ``dist``: OpenCV distortion coefficients (a calibration's), removed before back-projection."""
    if dist is not None and np.any(np.asarray(dist, float) != 0):
        import cv2

        K_cv = np.asarray(K, np.float64).copy()
        K_cv[:2, 2] -= 0.5  # OpenCV puts pixel i's centre at i
        xy = cv2.undistortPoints((np.asarray(uv, np.float64) - 0.5).reshape(-1, 1, 2), K_cv,
                                 np.asarray(dist, np.float64)).reshape(-1, 2)
        return np.stack([xy[:, 0] * z, xy[:, 1] * z, np.asarray(z, np.float64) * np.ones(len(xy))], axis=1)
    x = (uv[:, 0] - K[0, 2]) / K[0, 0] * z
    y = (uv[:, 1] - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=1)


def _rect_pixels(rect, shape, along_frac: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Integer pixel indices (rows, cols) whose centres lie in the rectangle (its central ``along_frac``
    along the grasp axis)."""
    x, y, w, h, th = (float(v) for v in rect[:5])
    H, W = shape
    r = int(np.ceil(0.5 * np.hypot(w, h))) + 1
    x0, x1 = max(int(x) - r, 0), min(int(x) + r + 1, W)
    y0, y1 = max(int(y) - r, 0), min(int(y) + r + 1, H)
    if x0 >= x1 or y0 >= y1:
        return np.zeros(0, int), np.zeros(0, int)
    jj, ii = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
    du, dv = jj + 0.5 - x, ii + 0.5 - y
    a = du * np.cos(th) - dv * np.sin(th)  # along the axis (cos th, -sin th)
    b = du * np.sin(th) + dv * np.cos(th)  # across it
    m = (np.abs(a) <= along_frac * w / 2) & (np.abs(b) <= max(h, 2.0) / 2)
    return ii[m], jj[m]


def grasp_pose_from_rect(rect, depth_m: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray,
                         stroke_m: float, z_min_m: float = 0.0, dist=None) -> GraspPose:
    """The 6-DoF top-down grasp for image rectangle ``rect`` (x, y, w, h, theta[, score]).

    The object's top is the 90th percentile height (base frame) of the depth points in the rectangle's
    central half; the table's is the 10th percentile over the whole rectangle (the jaws land beside the
    object). The pads go ``GRASP_DEPTH_M`` below the top (at most half the object's height), never lower
    than ``z_min_m``. The centre, closing axis and width come from casting the rectangle's centre and jaw
    points onto the horizontal plane of the object's top. Raises ``UnreachableError`` without valid depth.
    """
    rect = np.asarray(rect, dtype=np.float64)
    depth = np.asarray(depth_m, dtype=np.float64)
    R, t = T_base_camera[:3, :3], T_base_camera[:3, 3]

    def points(rows, cols):
        z = depth[rows, cols]
        ok = np.isfinite(z) & (z > 0)
        uv = np.stack([cols[ok] + 0.5, rows[ok] + 0.5], axis=1)
        return _backproject(uv, z[ok], K, dist) @ R.T + t

    inner = points(*_rect_pixels(rect, depth.shape, 0.5))
    whole = points(*_rect_pixels(rect, depth.shape, 1.0))
    if len(inner) < 3 or len(whole) < 3:
        raise UnreachableError("The grasp rectangle has no valid depth readings.")
    top_z = float(np.percentile(inner[:, 2], 90))
    table_z = float(np.percentile(whole[:, 2], 10))
    height = max(top_z - table_z, 0.0)
    z = max(top_z - min(GRASP_DEPTH_M, 0.5 * height), z_min_m)
    # Centre and jaw points: the rectangle's pixels cast onto the horizontal plane of the object's top.
    x, y, w, _, th = rect[:5]
    axis_px = np.array([np.cos(th), -np.sin(th)])
    uv = np.array([[x, y], [x, y] - axis_px * w / 2, [x, y] + axis_px * w / 2])
    rays = _backproject(uv, np.ones(3), K, dist) @ R.T
    if np.any(rays[:, 2] > -1e-3):
        raise UnreachableError("The camera looks too flat at the grasp to place it on the object.")
    P = t + rays * ((top_z - t[2]) / rays[:, 2])[:, None]
    width = float(np.linalg.norm(P[2] - P[1]))
    axis = P[2] - P[1]
    axis[2] = 0.0
    if np.linalg.norm(axis) < 1e-9:
        raise UnreachableError("The grasp axis is vertical in the base frame; a top-down grasp cannot close on it.")
    x_axis = axis / np.linalg.norm(axis)
    z_axis = np.array([0.0, 0.0, -1.0])
    y_axis = np.cross(z_axis, x_axis)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x_axis, y_axis, z_axis
    T[:3, 3] = [P[0, 0], P[0, 1], z]
    return GraspPose(T, min(width, stroke_m), rect, top_z)


def depth_cloud(depth_m: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray, dist=None) -> np.ndarray:
    """Base-frame points [N, 3] of every valid depth pixel."""
    depth = np.asarray(depth_m, dtype=np.float64)
    rows, cols = np.nonzero(np.isfinite(depth) & (depth > 0))
    uv = np.stack([cols + 0.5, rows + 0.5], axis=1)
    return _backproject(uv, depth[rows, cols], K, dist) @ T_base_camera[:3, :3].T + T_base_camera[:3, 3]


def gripper_collides(pose: GraspPose, cloud_base: np.ndarray, open_width_m: float, min_points: int = 3) -> bool:
    """Whether the open gripper, coming straight down to the grasp, would land on something the camera sees:
    at least ``min_points`` points of ``cloud_base`` [N, 3] higher than ``JAW_COLLISION_MARGIN_M`` above
    either pad's tips inside that pad's footprint (``PAD_THICKNESS_M`` beyond the opening along the closing
    axis, ``PAD_WIDTH_M`` across it), or above the palm's underside (``PALM_ABOVE_TIPS_M`` over the tips)
    inside its footprint (``PALM_LENGTH_M`` x ``PALM_WIDTH_M``): a part of the object or a neighbour taller
    than the fingers are long stops the palm. Points hidden from the camera are not checked."""
    T = pose.T_base_tcp
    rel = cloud_base - T[:3, 3]
    a = rel @ T[:3, 0]  # along the closing axis
    b = rel @ T[:3, 1]  # across it
    z = cloud_base[:, 2]
    tip_z = T[2, 3] - FINGERTIP_BELOW_TCP_M
    half = open_width_m / 2
    in_pad = (np.abs(a) >= half) & (np.abs(a) <= half + PAD_THICKNESS_M) & (np.abs(b) <= PAD_WIDTH_M / 2)
    in_palm = (np.abs(a) <= PALM_LENGTH_M / 2) & (np.abs(b) <= PALM_WIDTH_M / 2)
    hits = (in_pad & (z > tip_z + JAW_COLLISION_MARGIN_M)) | \
        (in_palm & (z > tip_z + PALM_ABOVE_TIPS_M - JAW_COLLISION_MARGIN_M))
    return int(np.count_nonzero(hits)) >= min_points


def _nothing_between_jaws(pose: GraspPose, table_z_m: float) -> bool:
    return pose.top_z_m - table_z_m < MIN_OBJECT_HEIGHT_M


def top_down_feasible(pose: GraspPose, cloud_base: np.ndarray, table_z_m: float, opening_m: float) -> bool:
    """Whether a parallel gripper coming straight down can hold ``pose`` as far as the camera can tell: the
    rectangle's centre stands at least ``MIN_OBJECT_HEIGHT_M`` above the table top ``table_z_m`` (something
    between the jaws) and the gripper, open ``opening_m``, lands on nothing it sees (``gripper_collides``)."""
    return not _nothing_between_jaws(pose, table_z_m) and not gripper_collides(pose, cloud_base, opening_m)


def order_poses(poses: list, cloud_base: np.ndarray, table_z_m: float, open_width) -> list:
    """Candidates in the order to try them: the detector's (best first), except that those with nothing
    between the jaws (the depth in the rectangle's centre is within ``MIN_OBJECT_HEIGHT_M`` of the table
    top ``table_z_m``) go last, and before them those whose pads or palm would come down on something
    (``gripper_collides`` with ``open_width(pose)``). The order keeps them (a heuristic's false alarm must
    not stop a robot); ``top_down_feasible`` is the same test as one verdict."""
    return sorted(poses, key=lambda ps: (_nothing_between_jaws(ps, table_z_m),
                                         gripper_collides(ps, cloud_base, open_width(ps))))


def open_width_m(pose: GraspPose, stroke_m: float) -> float:
    """How far to open for ``pose``: the object's width plus ``OPEN_MARGIN_M``, at most the stroke."""
    return min(stroke_m, pose.width_m + OPEN_MARGIN_M)


def table_height_m(cloud_base: np.ndarray) -> float:
    """An estimate of the table top's height (base frame) from the points the camera sees: their 10th
    percentile height (the table is most of a tabletop view; the objects stand above it)."""
    if len(cloud_base) == 0:
        raise UnreachableError("The depth image has no valid readings.")
    return float(np.percentile(cloud_base[:, 2], 10))


def lowest_tcp_z_m(prof, table_z_m: float) -> float:
    """The lowest tool-centre point the loop sends the gripper to: the pads' tips ``TABLE_CLEARANCE_M``
    above the table top, and inside the profile's workspace."""
    return max(prof.workspace.min_xyz_m[2], table_z_m + FINGERTIP_BELOW_TCP_M + TABLE_CLEARANCE_M)


def feasible_grasps(prof, grasps, obs, table_z_m: float | None = None) -> np.ndarray:
    """For each image rectangle of ``grasps`` [N, >=5] on observation ``obs`` (its ``depth_m``, ``K`` and
    ``T_base_camera``) and robot profile ``prof``: whether the grasp loop's top-down grasp for it is
    ``top_down_feasible`` (bool [N]; a rectangle without valid depth is not). ``table_z_m`` None: estimated
    from the depth (``table_height_m``), as the loop does without one."""
    cloud = depth_cloud(obs.depth_m, obs.K, obs.T_base_camera)
    ok = np.zeros(len(grasps), bool)
    if len(cloud) == 0:
        return ok
    if table_z_m is None:
        table_z_m = table_height_m(cloud)
    z_min, stroke = lowest_tcp_z_m(prof, table_z_m), prof.gripper.stroke_m
    for i, g in enumerate(grasps):
        try:
            pose = grasp_pose_from_rect(g, obs.depth_m, obs.K, obs.T_base_camera, stroke, z_min)
        except UnreachableError:
            continue
        ok[i] = top_down_feasible(pose, cloud, table_z_m, open_width_m(pose, stroke))
    return ok


def flipped(T_base_tcp: np.ndarray) -> np.ndarray:
    """The same parallel-jaw grasp turned half a turn about the approach axis."""
    return T_base_tcp @ np.diag([-1.0, -1.0, 1.0, 1.0])
