"""Calibration in simulation: a pybullet iiwa moves a ChArUco board (or a flange camera) through generated,
well-spread, reachable poses; the board is a textured mesh quad (a ``GEOM_BOX`` texture would only show a
mirrored sub-tile of it).

The robot is the lgdkit ``sim`` backend (``lgdkit.backends``: the profile's iiwa + gripper, its IK, Ruckig
joint moves streamed through the backend's safety layer); the board and the calibration camera are added to
its pybullet world. The pose recorded per view is the one the backend reports after the move (forward
kinematics of the measured joints), as a real controller would. The camera model is the one used everywhere in lgdkit:
``fy = (H/2) / tan(fov_y/2)``, OpenGL camera -> OpenCV camera by ``diag(1, -1, -1)``.
"""

from __future__ import annotations

import logging
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from lgdkit.bullet import quiet_fds
from lgdkit.calibration.board import BoardSpec, board_corners_m, make_board_image
from lgdkit.calibration.detect import project_points
from lgdkit.calibration.handeye import check_mode
from lgdkit.calibration.pipeline import calibrate_views, collect_views
from lgdkit.calibration.result import CalibrationResult
from lgdkit.calibration.se3 import inv_T, make_T, transform_error
from lgdkit.errors import InputError, SafetyError, UnreachableError
from lgdkit.se3 import R_to_quat_xyzw, quat_xyzw_to_R

if TYPE_CHECKING:
    from lgdkit.backends.config import RobotProfile

log = logging.getLogger(__name__)

SIM_ROBOT_PROFILE = "iiwa_sim"
IIWA_URDF = "kuka_iiwa/model.urdf"
IIWA_FLANGE_LINK = 6
IIWA_HOME_Q = (0.0, 0.6, 0.0, -1.2, 0.0, 1.0, 0.0)


@dataclass(frozen=True)
class SimCamera:
    """The simulated camera (pinhole, no distortion), rendered by TinyRenderer."""

    width: int = 640
    """Image width, pixels."""
    height: int = 480
    """Image height, pixels."""
    fov_y_deg: float = 50.0
    """Vertical field of view, degrees."""
    near_m: float = 0.05
    """Near clipping plane, metres."""
    far_m: float = 5.0
    """Far clipping plane, metres."""
    supersample: int = 2
    """Render at this many times the size and area-average down: anti-aliased edges, as a real sensor
    integrates light over each pixel (TinyRenderer samples one point per pixel)."""

    @property
    def K(self) -> np.ndarray:
        """True intrinsics of the delivered image (OpenCV pixel centres).

        TinyRenderer puts the principal point at (W/2, H/2 - 1) of its own raster (measured: a board rendered
        at a known pose reprojects with zero mean offset); area-averaging by ``s`` maps raster x to
        (x + 0.5)/s - 0.5.
        """
        s = self.supersample
        f = (self.height / 2.0) / np.tan(np.radians(self.fov_y_deg) / 2.0)
        cx = (s * self.width / 2.0 + 0.5) / s - 0.5
        cy = (s * self.height / 2.0 - 1.0 + 0.5) / s - 0.5
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def _rot(axis, deg: float) -> np.ndarray:
    a = np.asarray(axis, np.float64)
    return cv2.Rodrigues(a / np.linalg.norm(a) * np.radians(deg))[0]


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_base_camera`` (OpenCV axes: z forward, y down) for a camera at ``eye`` looking at ``target``."""
    eye, target = np.asarray(eye, np.float64), np.asarray(target, np.float64)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, np.float64))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.stack([x, y, z], axis=1), eye)


def side_mounted_board(spec: BoardSpec) -> np.ndarray:
    """``T_flange_board`` of a board on an L-bracket beside the gripper, printed side facing back along -z of
    the tool: a camera looking down at a tool that points down sees it (eye-to-hand, overhead camera)."""
    w, h = spec.size_m
    return make_T(_rot([0, 0, 1], 4), [-w / 2, 0.07, 0.0])


def default_truth(mode: str, spec: BoardSpec) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) of the simulated setup: where the camera and the board really are (see handeye's docstring)."""
    check_mode(mode)
    w, h = spec.size_m
    board_centre = make_T(np.eye(3), [-w / 2, -h / 2, 0.0])  # board frame relative to its centre
    if mode == "eye-to-hand":
        # A fixed camera in front of the robot, looking back at its workspace; the board on a 6 cm stand-off
        # plate on the flange (clear of the last link's housing), printed side out along the flange z (board
        # z points back into the flange), a little off-centre.
        X = look_at([1.30, 0.30, 0.95], [0.55, 0.0, 0.50])
        Y = make_T(_rot([1, 0, 0], 180) @ _rot([0, 0, 1], 8), [0.012, -0.008, 0.060]) @ board_centre
    else:
        # A camera on the flange, offset from the tool axis and looking along it; the board flat on the floor.
        X = make_T(_rot([0, 0, 1], 90) @ _rot([1, 0, 0], -6), [0.065, 0.010, 0.030])
        Y = make_T(_rot([1, 0, 0], 180) @ _rot([0, 0, 1], 15), [0.60, 0.05, 0.001]) @ board_centre
    return X, Y


SMALL_IMAGE_PX = 400
"""Cameras whose shorter image side is under this get :data:`SMALL_CAMERA_BOARD` and
:data:`SMALL_IMAGE_SUPERSAMPLE` by default."""
SMALL_IMAGE_SUPERSAMPLE = 4
"""Supersampling of a small profile camera's render: at 224 px, 4x4 area-averaging (vs 2x2) halves the
hand-eye error (measured, docs/calibration.md): edges and corners carry sub-pixel information."""
SMALL_CAMERA_BOARD = BoardSpec(squares_x=5, squares_y=4, square_m=0.040, marker_m=0.030, dictionary="DICT_4X4_50")
"""The sim board for small cameras (224 px): 200 x 160 mm, so it fits, large, in the view of a camera 0.5 m
above the table; 4x4-bit markers (6 cells across with the border instead of 7) decode at ~3 px per cell."""


def board_for_camera(width_px: int, height_px: int) -> BoardSpec:
    """The default sim board for an image of this size (:data:`SMALL_CAMERA_BOARD` below
    :data:`SMALL_IMAGE_PX`, else the default 7 x 5 board)."""
    return SMALL_CAMERA_BOARD if min(width_px, height_px) < SMALL_IMAGE_PX else BoardSpec()


class SimCalibrationScene:
    """A pybullet calibration rig (:class:`~lgdkit.calibration.pipeline.CalibrationRig`): robot, board, camera.

    ``robot="backend"`` (default): the lgdkit ``sim`` robot backend for ``profile`` (its URDF, joint and
    workspace limits, IK, Ruckig motion streamed through the backend's safety checks); the "flange" is the
    profile's ``tcp_link``, whose pose the backend reports. ``robot="iiwa"``: the bare ``pybullet_data`` iiwa,
    teleported to each IK solution (flange = its last link), for quick experiments.

    ``X`` / ``Y``: the true camera and board transforms (:func:`default_truth` when omitted), in the robot
    base frame. With the backend, eye-to-hand, and a profile whose camera is ``source = "fixed"``, the camera
    calibrated is the profile's (its ``T_base_camera``, size, and the field of view of its ``K``) and the board
    sits beside the gripper (:func:`side_mounted_board`). ``camera``: the simulated camera (default
    :class:`SimCamera`). ``floor``: draw a grey floor (a realistic background; about 2x the render time).
    ``spec=None``: the board suited to the camera's size (:func:`board_for_camera`).
    """

    def __init__(self, mode: str, spec: BoardSpec | None = BoardSpec(), camera: SimCamera | None = None,
                 X: np.ndarray | None = None, Y: np.ndarray | None = None, texture_px_per_mm: float = 5.0,
                 floor: bool = True, robot: str = "backend", profile: str | RobotProfile = "iiwa_2f85_sim"):
        from lgdkit.bullet import import_pybullet

        p = import_pybullet()

        check_mode(mode)
        if robot not in ("backend", "iiwa"):
            raise InputError(f"Unknown sim robot '{robot}' (backend or iiwa).")
        self.mode = mode
        self._p = p
        self._tmp = Path(tempfile.mkdtemp(prefix="lgdkit_calib_"))
        self._robot = None
        self.client = None
        self.profile_K = None
        """The profile's K of the camera calibrated (fixed camera, eye-to-hand), else None."""
        try:
            if robot == "backend":
                self._connect_backend(profile)
                cam_cfg = self._robot.profile.camera
                fixed = mode == "eye-to-hand" and cam_cfg.source == "fixed" and cam_cfg.T_base_camera is not None
                if fixed and cam_cfg.K is not None:
                    self.profile_K = np.asarray(cam_cfg.K, np.float64)
                    if camera is None:
                        fy = float(self.profile_K[1, 1])
                        small = min(cam_cfg.width_px, cam_cfg.height_px) < SMALL_IMAGE_PX
                        camera = SimCamera(width=cam_cfg.width_px, height=cam_cfg.height_px,
                                           fov_y_deg=float(np.degrees(2 * np.arctan(cam_cfg.height_px / 2 / fy))),
                                           supersample=SMALL_IMAGE_SUPERSAMPLE if small else 2)
            else:
                fixed = False
                self._connect_iiwa()
            self.camera = SimCamera() if camera is None else camera
            if spec is None:
                spec = board_for_camera(self.camera.width, self.camera.height)
            self.spec = spec
            X0, Y0 = default_truth(mode, spec)
            if fixed:
                X0, Y0 = np.asarray(cam_cfg.T_base_camera, np.float64), side_mounted_board(spec)
            self.X = X0 if X is None else np.asarray(X, np.float64)
            self.Y = Y0 if Y is None else np.asarray(Y, np.float64)
            c = self.client
            if floor:
                vis = c.createVisualShape(p.GEOM_BOX, halfExtents=[3, 3, 0.005], rgbaColor=[0.55, 0.55, 0.5, 1])
                z_floor = float(self.T_world_base[2, 3]) - 0.006
                c.createMultiBody(baseMass=0, baseVisualShapeIndex=vis, basePosition=[0, 0, z_floor])
            self.board_body = self._make_board_body(texture_px_per_mm)
            self._place_board()
        except BaseException:
            self.close()
            raise

    def _connect_backend(self, profile: str | RobotProfile) -> None:
        from lgdkit.backends import create_robot

        self._robot = create_robot("sim", profile)
        with quiet_fds(stderr=False):
            self._robot.connect()
        self.arm = self._robot.arm
        self.client = self._robot.world.client
        self.T_world_base = self._robot.world.T_world_base
        self.robot_profile = self._robot.profile.name
        self.pose_link = self._robot.profile.arm.tcp_link
        self.home_q = np.asarray(self._robot.profile.arm.home_rad, np.float64)

    def _connect_iiwa(self) -> None:
        import pybullet_data

        from lgdkit.bullet import new_client

        p = self._p
        with quiet_fds(stderr=False):
            self.client = new_client()
        c = self.client
        c.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.iiwa = c.loadURDF(IIWA_URDF, [0, 0, 0], useFixedBase=True)
        self.joints = [j for j in range(c.getNumJoints(self.iiwa))
                       if c.getJointInfo(self.iiwa, j)[2] == p.JOINT_REVOLUTE]
        info = [c.getJointInfo(self.iiwa, j) for j in self.joints]
        self.q_lower = np.array([i[8] for i in info])
        self.q_upper = np.array([i[9] for i in info])
        self.T_world_base = np.eye(4)
        self.robot_profile = SIM_ROBOT_PROFILE
        self.pose_link = info[-1][12].decode()
        self.home_q = np.asarray(IIWA_HOME_Q)
        self._set_q(self.home_q)

    # -- scene ---------------------------------------------------------------------------------------------
    def _make_board_body(self, px_per_mm: float) -> int:
        """A textured quad in the board frame (the printed board with its margin), visible from -z."""
        c, p, spec = self.client, self._p, self.spec
        tex_path = self._tmp / "board.png"
        cv2.imwrite(str(tex_path), cv2.cvtColor(make_board_image(spec, px_per_mm), cv2.COLOR_GRAY2BGR))
        w, h = spec.size_m
        m = spec.margin_m
        corners = [(-m, -m), (w + m, -m), (w + m, h + m), (-m, h + m)]
        uvs = [(0, 1), (1, 1), (1, 0), (0, 0)]  # image top-left = board (-m, -m); texture v runs upwards
        obj = self._tmp / "board.obj"
        with obj.open("w") as f:
            f.writelines(f"v {x:.6f} {y:.6f} 0\n" for x, y in corners)
            f.writelines(f"vt {u} {v}\n" for u, v in uvs)
            f.write("vn 0 0 -1\n")
            # Wound to face -z (the camera side of the board frame); TinyRenderer culls back faces.
            f.write("f 1/1/1 3/3/1 2/2/1\nf 1/1/1 4/4/1 3/3/1\n")
        vis = c.createVisualShape(p.GEOM_MESH, fileName=str(obj), meshScale=[1, 1, 1])
        body = c.createMultiBody(baseMass=0, baseCollisionShapeIndex=-1, baseVisualShapeIndex=vis)
        c.changeVisualShape(body, -1, textureUniqueId=c.loadTexture(str(tex_path)), rgbaColor=[1, 1, 1, 1])
        return body

    def _set_q(self, q) -> None:
        for j, v in zip(self.joints, q):
            self.client.resetJointState(self.iiwa, j, float(v))

    def _place_board(self) -> None:
        T = self.flange_pose() @ self.Y if self.mode == "eye-to-hand" else self.Y
        T = self.T_world_base @ T
        self.client.resetBasePositionAndOrientation(self.board_body, T[:3, 3].tolist(),
                                                    R_to_quat_xyzw(T[:3, :3]).tolist())

    def T_base_camera(self) -> np.ndarray:
        """True camera pose now."""
        return self.X if self.mode == "eye-to-hand" else self.flange_pose() @ self.X

    # -- rig interface ---------------------------------------------------------------------------------------
    def flange_pose(self) -> np.ndarray:
        """``T_base_flange`` as the robot reports it (forward kinematics of the measured joints)."""
        if self._robot is not None:
            return self.arm.tcp_pose()
        st = self.client.getLinkState(self.iiwa, IIWA_FLANGE_LINK, computeForwardKinematics=True)
        return make_T(quat_xyzw_to_R(st[5]), st[4])

    def solve_ik(self, T_base_flange: np.ndarray, pos_tol_m: float = 1e-4, rot_tol_deg: float = 0.02):
        """Joint positions reaching ``T_base_flange`` within the robot's limits (and workspace), or None."""
        if self._robot is not None:
            try:
                self.arm.check_pose(T_base_flange)
                return self.arm.kinematics.ik(T_base_flange, self.home_q)
            except (UnreachableError, SafetyError):
                return None
        pos = T_base_flange[:3, 3].tolist()
        orn = R_to_quat_xyzw(T_base_flange[:3, :3]).tolist()
        for seed in (self.home_q, None):
            if seed is not None:
                self._set_q(seed)
            for _ in range(6):
                q = self.client.calculateInverseKinematics(self.iiwa, IIWA_FLANGE_LINK, pos, orn,
                                                           maxNumIterations=200, residualThreshold=1e-7)
                q = np.asarray(q[: len(self.joints)])
                self._set_q(q)
                dt, dr = transform_error(self.flange_pose(), T_base_flange)
                if dt < pos_tol_m * 1e3 and dr < rot_tol_deg:
                    if np.all(q >= self.q_lower) and np.all(q <= self.q_upper):
                        return q
                    break
        return None

    def board_unoccluded(self, q, T_base_camera: np.ndarray, points_board: np.ndarray) -> bool:
        """True if no robot link lies between the camera and any of ``points_board`` with the arm at ``q``.

        Rays are cast in the IK client (the robot alone, base at the origin), so the check needs no motion.
        """
        if self._robot is not None:
            kin = self.arm.kinematics
            client = kin.client
            kin.fk(q)  # sets the kinematics client's joints to q
        else:
            client = self.client
            self._set_q(q)
        T_base_board = self.flange_pose_at(q) @ self.Y if self.mode == "eye-to-hand" else self.Y
        pts = (T_base_board[:3, :3] @ np.asarray(points_board, np.float64).T).T + T_base_board[:3, 3]
        if self._robot is None:
            pts = (self.T_world_base[:3, :3] @ pts.T).T + self.T_world_base[:3, 3]
        start = T_base_camera[:3, 3]
        # Stop each ray 5 mm short of the board: the board itself has no collision shape, the robot has.
        ends = [start + (pt - start) * (1.0 - 0.005 / max(np.linalg.norm(pt - start), 1e-6)) for pt in pts]
        hits = client.rayTestBatch([start.tolist()] * len(ends), [e.tolist() for e in ends])
        return all(h[0] == -1 for h in hits)

    def flange_pose_at(self, q) -> np.ndarray:
        """``T_base_flange`` at joint positions ``q`` (forward kinematics, no motion)."""
        if self._robot is not None:
            return self.arm.kinematics.fk(q)
        self._set_q(q)
        return self.flange_pose()

    def move_to(self, T_base_flange: np.ndarray) -> None:
        """Backend: IK from the current joints, then a Ruckig joint move through the backend (its safety
        checks included). Bare iiwa: teleport to the IK solution."""
        T_base_flange = np.asarray(T_base_flange, np.float64)
        if self._robot is not None:
            try:
                q = self.arm.kinematics.ik(T_base_flange, self.arm.joint_positions())
            except UnreachableError:  # not from here: from home, as generate_targets checked it
                q = self.arm.kinematics.ik(T_base_flange, self.home_q)
            try:
                self.arm.move_joints(q)
            except SafetyError as err:  # the straight joint-space path leaves the workspace: go via home
                log.debug("direct move refused (%s); moving through home", err)
                self.arm.move_joints(self.home_q)
                self.arm.move_joints(q)
        else:
            q = self.solve_ik(T_base_flange)
            if q is None:
                raise UnreachableError("The sim robot cannot reach this calibration pose.")
            self._set_q(q)
        self._place_board()

    def capture(self) -> np.ndarray:
        cam, p = self.camera, self._p
        s = cam.supersample
        T_gl = self.T_world_base @ self.T_base_camera() @ np.diag([1.0, -1.0, -1.0, 1.0])
        view = np.linalg.inv(T_gl).T.reshape(-1).tolist()
        proj = self.client.computeProjectionMatrixFOV(cam.fov_y_deg, cam.width / cam.height, cam.near_m, cam.far_m)
        _, _, rgba, _, _ = self.client.getCameraImage(
            cam.width * s, cam.height * s, view, proj, renderer=p.ER_TINY_RENDERER, shadow=0,
            lightAmbientCoeff=0.8, lightDiffuseCoeff=0.25, lightSpecularCoeff=0.0,
            flags=p.ER_NO_SEGMENTATION_MASK)
        rgb = np.asarray(rgba, np.uint8).reshape(cam.height * s, cam.width * s, 4)[..., :3]
        if s > 1:
            rgb = cv2.resize(rgb, (cam.width, cam.height), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(rgb)

    def close(self) -> None:
        if self._robot is not None:
            self._robot.disconnect()
            self._robot = None
        elif self.client is not None:
            self.client.disconnect()
        self.client = None
        shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def distance_range(spec: BoardSpec, camera: SimCamera, fill=(0.45, 0.75)) -> tuple[float, float]:
    """Camera-board distances (metres) at which the board, seen square on, spans ``fill`` (min, max) of the
    image: the board's longer side (with its margin) against the image's shorter side."""
    w, h = spec.size_m
    long_m = max(w, h) + 2 * spec.margin_m
    f = float(camera.K[1, 1])
    short_px = min(camera.width, camera.height)
    return f * long_m / (fill[1] * short_px), f * long_m / (fill[0] * short_px)


def generate_targets(scene: SimCalibrationScene, n_views: int, seed: int = 0, distance_m=None,
                     tilt_deg=(15.0, 40.0), roll_deg: float = 35.0, image_margin_px: float = 15.0,
                     candidates_per_view: int = 6, min_square_px: float = 20.0,
                     floor_clearance_m: float = 0.03) -> list[np.ndarray]:
    """``n_views`` flange poses that show the whole board to the camera from well-spread viewpoints.

    Board poses in the camera are sampled (distance, position in the image, tilt about a random in-plane axis,
    roll about the normal); the distance range defaults to :func:`distance_range` (the board large in this
    camera's image, from its K). Dropped before any move: boards that leave the image (less
    ``image_margin_px``), whose smallest projected square side is under ``min_square_px`` (markers too small
    to decode), that would dip within ``floor_clearance_m`` of the table top (base z = 0; eye-to-hand, where
    the board moves), that the robot cannot reach or that the arm hides. A greedy farthest-point pick over
    (rotation, image position, distance) then keeps the most spread-out ones.
    """
    rng = np.random.default_rng(seed)
    spec, cam = scene.spec, scene.camera
    K = cam.K
    if distance_m is None:
        distance_m = distance_range(spec, cam)
    corners = board_corners_m(spec)
    w, h = spec.size_m
    outline = np.array([[-spec.margin_m, -spec.margin_m, 0], [w + spec.margin_m, -spec.margin_m, 0],
                        [w + spec.margin_m, h + spec.margin_m, 0], [-spec.margin_m, h + spec.margin_m, 0]])
    sq = spec.square_m
    grid = np.array([[i * sq, j * sq, 0.0] for j in range(spec.squares_y + 1) for i in range(spec.squares_x + 1)])
    centre = np.array([w / 2, h / 2, 0.0])
    want = n_views * candidates_per_view
    cands, feats = [], []
    attempts = 0
    while len(cands) < want and attempts < want * 20:
        attempts += 1
        d = rng.uniform(*distance_m)
        u = rng.uniform(0.3, 0.7) * cam.width
        v = rng.uniform(0.3, 0.7) * cam.height
        ray = np.linalg.solve(K, [u, v, 1.0])
        ray /= np.linalg.norm(ray)
        phi = rng.uniform(0, 2 * np.pi)
        R = _rot(ray, rng.uniform(-roll_deg, roll_deg)) @ _rot([np.cos(phi), np.sin(phi), 0.0],
                                                                rng.uniform(*tilt_deg))
        T_cb = make_T(R, d * ray - R @ centre)
        px = project_points(T_cb, outline, K, np.zeros(5))
        if (px.min(axis=0) < image_margin_px).any() or (px[:, 0] > cam.width - image_margin_px).any() \
                or (px[:, 1] > cam.height - image_margin_px).any():
            continue
        if (T_cb[:3, :3] @ np.array([0, 0, 1.0]))[2] < 0.3 or (T_cb[:3, :3] @ corners.T + T_cb[:3, 3:])[2].min() <= 0:
            continue  # the printed side must face the camera
        g = project_points(T_cb, grid, K, np.zeros(5)).reshape(spec.squares_y + 1, spec.squares_x + 1, 2)
        sides = np.concatenate([np.linalg.norm(np.diff(g, axis=0), axis=-1).ravel(),
                                np.linalg.norm(np.diff(g, axis=1), axis=-1).ravel()])
        if sides.min() < min_square_px:
            continue  # too small (or too oblique) in this camera for its markers to be decoded
        if scene.mode == "eye-to-hand":
            T_base_board = scene.X @ T_cb
            if (T_base_board[:3, :3] @ outline.T + T_base_board[:3, 3:])[2].min() < floor_clearance_m:
                continue  # the board would dip into the table (hidden, and the robot would hit it)
            T_bf = scene.X @ T_cb @ inv_T(scene.Y)
        else:
            T_bf = scene.Y @ inv_T(T_cb) @ inv_T(scene.X)
        q = scene.solve_ik(T_bf)
        if q is None:
            continue
        T_base_camera = scene.X if scene.mode == "eye-to-hand" else T_bf @ scene.X
        if not scene.board_unoccluded(q, T_base_camera, corners):
            continue
        cands.append(T_bf)
        rvec = cv2.Rodrigues(R)[0].ravel()
        feats.append(np.concatenate([np.degrees(rvec) / 20.0, [u / cam.width * 3, v / cam.height * 3, d / 0.1]]))
    if len(cands) < n_views:
        raise UnreachableError(f"Only {len(cands)} reachable calibration poses were found for {n_views} views; "
                               "move the camera or the board closer to the robot.")
    feats = np.stack(feats)
    picked = [0]
    dmin = np.linalg.norm(feats - feats[0], axis=1)
    while len(picked) < n_views:
        k = int(np.argmax(dmin))
        picked.append(k)
        dmin = np.minimum(dmin, np.linalg.norm(feats - feats[k], axis=1))
    return [cands[k] for k in picked]


def error_vs_truth(result: CalibrationResult, X_true: np.ndarray, K_true: np.ndarray) -> dict:
    """How far the calibration is from the simulator's ground truth."""
    dt, dr = transform_error(result.T, X_true)
    dK = np.abs(np.asarray(result.K) - K_true)
    return {"translation_mm": dt, "rotation_deg": dr, "transform": result.transform_name,
            "fx_px": float(dK[0, 0]), "fy_px": float(dK[1, 1]), "cx_px": float(dK[0, 2]), "cy_px": float(dK[1, 2])}


def run_sim_calibration(mode: str = "eye-to-hand", n_views: int = 15, seed: int = 0,
                        spec: BoardSpec | None = BoardSpec(), camera: SimCamera | None = None,
                        known_intrinsics: bool = False, floor: bool = True, robot: str = "backend",
                        profile: str | RobotProfile = "iiwa_2f85_sim",
                        **calib_kwargs) -> tuple[CalibrationResult, dict]:
    """Calibrate the simulated setup end to end; returns (result, error_vs_truth).

    ``known_intrinsics``: use the simulator's true K instead of calibrating it from the same views.
    ``spec=None``: the board suited to the camera (:func:`board_for_camera`).
    ``calib_kwargs`` go to :func:`~lgdkit.calibration.pipeline.calibrate_views`.
    """
    with SimCalibrationScene(mode, spec, camera, floor=floor, robot=robot, profile=profile) as scene:
        targets = generate_targets(scene, n_views, seed=seed)
        views, skipped = collect_views(scene, targets)
        K = scene.camera.K if known_intrinsics else None
        result = calibrate_views(views, scene.spec, mode, scene.robot_profile, K=K, skipped=skipped,
                                 flange_link=scene.pose_link, **calib_kwargs)
        return result, error_vs_truth(result, scene.X, scene.camera.K)
