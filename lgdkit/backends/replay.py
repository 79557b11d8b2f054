"""The ``replay`` backend: recorded RGB-D frames played back, so a perception run can be repeated and tested.

A recording is a folder (``lgdkit grasp --record-frames DIR`` writes one; any RGB-D recording converted to it
plays back too)::

    DIR/frames.jsonl        one JSON object per frame, in order:
                            {"rgb": "000000_rgb.png", "depth": "000000_depth.npy", "K": [[3 x 3]],
                             "T_base_camera": [[4 x 4]], "timestamp_s": 0.0}
    DIR/000000_rgb.png      the colour image (any format ``lgdkit.imageio.read_image`` reads)
    DIR/000000_depth.npy    float32 [H, W] metres, 0 or NaN = no reading (the recorder writes this, exact);
                            any depth ``lgdkit.imageio.read_depth`` reads plays back too (16-bit PNG/TIFF in
                            millimetres, as RGB-D cameras save it; float TIFF in metres)

``K`` are lgdkit's intrinsics (continuous pixels: pixel i's centre at i + 0.5), ``T_base_camera`` maps the
OpenCV camera frame into the robot's base frame (docs/architecture.md). ``FrameRecorder`` wraps any camera
and writes every frame it observes; ``ReplayCamera`` reads them back in order. The ``replay`` robot is the
fake arm and gripper with a ``ReplayCamera`` (``create_robot("replay", recording=DIR)``).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from lgdkit.backends import register_robot
from lgdkit.backends.base import CameraBackend, Observation, Robot
from lgdkit.backends.config import RobotProfile
from lgdkit.backends.fake import FakeRobot
from lgdkit.errors import BackendError, InputError

INDEX = "frames.jsonl"


class FrameRecorder(CameraBackend):
    """A camera that writes every frame of ``camera`` to the folder ``out_dir`` (the layout above)."""

    def __init__(self, camera: CameraBackend, out_dir):
        self.camera = camera
        self.out_dir = Path(out_dir).expanduser()
        self.count = 0

    def _connect(self) -> None:
        self.out_dir.mkdir(parents=True, exist_ok=True)
        (self.out_dir / INDEX).write_text("")
        self.camera.connect()

    def _disconnect(self) -> None:
        self.camera.disconnect()

    def _observe(self) -> Observation:
        from lgdkit.imageio import write_image

        obs = self.camera.observe()
        stem = f"{self.count:06d}"
        write_image(self.out_dir / f"{stem}_rgb.png", obs.rgb)
        np.save(self.out_dir / f"{stem}_depth.npy", np.asarray(obs.depth_m, np.float32))
        entry = {"rgb": f"{stem}_rgb.png", "depth": f"{stem}_depth.npy", "K": np.asarray(obs.K, float).tolist(),
                 "T_base_camera": np.asarray(obs.T_base_camera, float).tolist(), "timestamp_s": float(obs.timestamp_s)}
        with open(self.out_dir / INDEX, "a") as f:
            f.write(json.dumps(entry) + "\n")
        self.count += 1
        return obs


def read_index(recording) -> list[dict]:
    """The frame entries of a recording folder (``InputError`` if it is not one)."""
    path = Path(recording).expanduser() / INDEX
    if not path.is_file():
        raise InputError(f"'{recording}' is not a frame recording (no {INDEX} in it).")
    entries = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            e = json.loads(line)
            missing = [k for k in ("rgb", "depth", "K", "T_base_camera") if k not in e]
        except (json.JSONDecodeError, TypeError):
            missing = None
        if missing is None or missing or not isinstance(e, dict):
            raise InputError(f"Line {n} of {path} is not a frame entry (rgb, depth, K, T_base_camera).")
        entries.append(e)
    if not entries:
        raise InputError(f"The recording '{recording}' has no frames.")
    return entries


def load_frame(recording, entry: dict) -> Observation:
    """One frame of a recording as an ``Observation`` (``InputError`` for a missing or malformed file)."""
    from lgdkit.imageio import read_depth, read_image

    root = Path(recording).expanduser()
    rgb = read_image(root / entry["rgb"])
    depth = read_depth(root / entry["depth"])
    K = np.asarray(entry["K"], float)
    T = np.asarray(entry["T_base_camera"], float)
    if depth.shape != rgb.shape[:2] or K.shape != (3, 3) or T.shape != (4, 4):
        raise InputError(f"Frame '{entry['rgb']}' of the recording: the depth image is not the colour image's size, "
                         f"or K is not 3 x 3, or T_base_camera not 4 x 4.")
    return Observation(rgb, depth, K, T, float(entry.get("timestamp_s", 0.0)),
                       extras={"T_base_camera_source": f"recording {root.name}"})


class ReplayCamera(CameraBackend):
    """The frames of a recording folder, in order; ``loop``: start again after the last one."""

    def __init__(self, profile: RobotProfile, recording, loop: bool = False):
        self.profile = profile
        self.recording = Path(recording).expanduser()
        self.loop = loop
        self.entries = read_index(self.recording)
        self.played = 0

    def _observe(self) -> Observation:
        if self.played >= len(self.entries) and not self.loop:
            raise BackendError(f"The recording '{self.recording}' has no more frames ({len(self.entries)} played).")
        entry = self.entries[self.played % len(self.entries)]
        self.played += 1
        return load_frame(self.recording, entry)


class ReplayRobot(FakeRobot):
    senses_grasp = False


@register_robot("replay")
def make_replay_robot(profile: RobotProfile, gripper: str | None = None, recording=None, loop: bool = False,
                      **kwargs) -> Robot:
    """The fake arm and gripper, the camera played back from ``recording`` (a folder, the layout above).

    The gripper closes on nothing (``senses_grasp`` False): what it would have held is not in the recording.
    """
    from lgdkit.backends.fake import make_fake_robot

    if recording is None:
        raise InputError("The replay backend needs a frame recording (--replay DIR, written by --record-frames).")
    robot = make_fake_robot(profile, gripper=gripper, camera=ReplayCamera(profile, recording, loop=loop), box=None,
                            **kwargs)
    return ReplayRobot(robot.profile, robot.arm, robot.gripper, robot.camera)
