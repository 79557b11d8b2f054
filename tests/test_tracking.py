import math

import cv2
import numpy as np
import pytest

from lgdkit.imageio import VideoReader, VideoWriter
from lgdkit.tracking import GraspTracker, TrackerConfig, theta_from_doubled

W, H, FPS, N = 192, 144, 30.0, 75
GAP = range(40, 50)  # frames without the object; it comes back elsewhere
RECT_W, RECT_H = 44.0, 16.0


def truth(i: int) -> tuple[float, float, float] | None:
    """Centre (x, y) and theta of the object in frame i (None: not in view). theta crosses +pi/2."""
    if i in GAP:
        return None
    t = i / FPS
    x = 40 + 60 * t if i < GAP.start else 150 - 50 * (t - GAP.stop / FPS)
    y = 70 + 15 * math.sin(2 * t) if i < GAP.start else 40.0
    theta = 1.25 + 0.5 * t  # counter-clockwise on screen
    theta = (theta + math.pi / 2) % math.pi - math.pi / 2
    return x, y, theta


def angle_err(a, b):
    d = (a - b) % math.pi
    return min(d, math.pi - d)


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("trk") / "moving.mp4"
    with VideoWriter(path, FPS) as vw:
        for i in range(N):
            frame = np.full((H, W, 3), 30, np.uint8)
            g = truth(i)
            if g is not None:
                # OpenCV's angle is clockwise on screen (y down); ours is counter-clockwise.
                box = cv2.boxPoints(((g[0], g[1]), (RECT_W, RECT_H), -math.degrees(g[2])))
                cv2.fillPoly(frame, [np.round(box).astype(np.int32)], (230, 200, 60))
            vw.write(frame)
    return path


def measure(frame):
    """The object's grasp from the frame's pixels (moments), or None when it is not there."""
    mask = (frame.max(axis=2) > 128).astype(np.uint8)
    m = cv2.moments(mask, binaryImage=True)
    if m["m00"] < 50:
        return None
    cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
    mu20, mu02, mu11 = m["mu20"] / m["m00"], m["mu02"] / m["m00"], m["mu11"] / m["m00"]
    theta = -0.5 * math.atan2(2 * mu11, mu20 - mu02)
    lam1 = 0.5 * (mu20 + mu02) + math.sqrt(0.25 * (mu20 - mu02) ** 2 + mu11 ** 2)
    return np.array([cx, cy, math.sqrt(12 * lam1), RECT_H, theta, 0.9])


def test_tracker_on_written_video(video):
    rng = np.random.default_rng(3)
    tracker = GraspTracker(TrackerConfig(pos_std_px=3.0, angle_std_rad=0.08, size_std_px=3.0, max_misses=4))
    raw_err, trk_err, raw_ang, trk_ang, outlier_err, after_gap = [], [], [], [], [], []
    n_pure_outliers = 0
    with VideoReader(video) as vr:
        assert vr.fps == pytest.approx(FPS)
        frames = list(vr)
    assert len(frames) == N
    for i, frame in enumerate(frames):
        m = measure(frame)
        g = truth(i)
        assert (m is None) == (g is None)
        dets = None
        if m is not None:
            noisy = m + np.array([*rng.normal(0, 3.0, 2), rng.normal(0, 3.0), 0, rng.normal(0, 0.08), 0])
            distractor = np.array([rng.uniform(0, W), rng.uniform(0, H), 30, 15, rng.uniform(-1.5, 1.5), 0.3])
            dets = np.stack([noisy, distractor])
            if i % 7 == 3 and i > 5:  # the detector's best guess jumps onto something else
                wrong = np.array([(noisy[0] + 90) % W, (noisy[1] + 60) % H, 25, 12, noisy[4] + 1.2, 0.95])
                # Every other time it finds only that: the whole frame must be gated out.
                pure = i % 14 == 3
                n_pure_outliers += pure
                dets = wrong[None] if pure else np.stack([wrong, noisy, distractor])
        out = tracker.update(dets, i / FPS)
        if g is None:
            if i - GAP.start >= tracker.config.max_misses - 1:
                assert out is None, f"frame {i}: the lost target is still reported"
            continue
        assert out is not None and out.shape == (6,) and out.dtype == np.float32
        assert -math.pi / 2 <= out[4] < math.pi / 2
        e_trk = math.hypot(out[0] - g[0], out[1] - g[1])
        if i in (GAP.stop, GAP.stop + 1):
            after_gap.append(e_trk)
        if i < 6 or GAP.stop <= i < GAP.stop + 5:
            continue  # the filter is settling
        top = dets[np.argmax(dets[:, 5])]
        raw_err.append(math.hypot(top[0] - g[0], top[1] - g[1]))
        raw_ang.append(angle_err(top[4], g[2]))
        trk_err.append(e_trk)
        trk_ang.append(angle_err(out[4], g[2]))
        if i % 7 == 3:
            outlier_err.append(e_trk)
    # The filter beats the raw detector, in position and in angle (the angle crosses +-pi/2 on the way).
    assert np.mean(trk_err) < 0.5 * np.mean(raw_err)
    assert np.median(trk_err) < np.median(raw_err)
    assert np.mean(trk_ang) < np.mean(raw_ang)
    # Outliers are gated out: the track never jumps onto them.
    assert max(outlier_err) < 8.0
    assert n_pure_outliers >= 4 and tracker.n_rejected == n_pure_outliers
    # After the gap the target is re-acquired at its new place at once.
    assert max(after_gap) < 8.0
    assert tracker.n_acquired == 2


def test_reacquires_when_the_target_jumps():
    # The object teleports: every later measurement is gated out, until max_misses frames pass.
    tracker = GraspTracker(TrackerConfig(max_misses=3))
    g = np.array([[50, 50, 40, 20, 0.3, 0.9]], np.float32)
    far = np.array([[150, 120, 40, 20, 0.3, 0.9]], np.float32)
    for k in range(5):
        out = tracker.update(g, k * 0.1)
    np.testing.assert_allclose(out[:2], [50, 50], atol=0.5)
    statuses = []
    for k in range(5, 9):
        out = tracker.update(far, k * 0.1)
        statuses.append(tracker.status)
    assert statuses[:2] == ["coasting", "coasting"]
    assert tracker.n_rejected >= 2 and tracker.n_acquired == 2
    np.testing.assert_allclose(out[:2], [150, 120], atol=2.0)


def test_angle_wraps_through_half_pi():
    # Measurements alternate just below +pi/2 and just above -pi/2: the same physical grasp.
    tracker = GraspTracker()
    for k in range(20):
        th = 1.55 if k % 2 else -1.55
        out = tracker.update(np.array([[80, 60, 40, 20, th, 0.8]]), k / 30)
    assert tracker.status == "tracking" and tracker.n_rejected == 0
    assert angle_err(out[4], math.pi / 2) < 0.03
    assert theta_from_doubled(-1.0, 0.0) == -math.pi / 2


def test_empty_and_none_inputs():
    tracker = GraspTracker()
    assert tracker.update(None, 0.0) is None
    assert tracker.update(np.zeros((0, 6)), 0.1) is None
    assert tracker.status == "lost"
