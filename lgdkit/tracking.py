"""A Kalman filter (filterpy) that follows one chosen grasp across the frames of a stream.

State (8): centre ``x, y`` (px), its velocity ``vx, vy`` (px/s), the angle as ``c = cos 2theta``,
``s = sin 2theta``, and the rectangle's ``w`` (opening) and ``h`` (jaw size) in px. A grasp rectangle is
pi-periodic in theta, so its angle lives on the doubled-angle circle: (c, s) are linear measurements, and
neither the innovation nor the average ever needs wrapping (theta = atan2(s, c) / 2, in [-pi/2, pi/2)).

Motion: constant velocity for the centre (white-noise acceleration), random walks for (c, s, w, h).

Each update takes, among the frame's candidate grasps inside the chi-square gate around the prediction
(Mahalanobis distance), the best-scoring one; candidates outside the gate are outliers and are not used, and
a frame with none inside only advances the prediction (the filter coasts). After ``max_misses`` frames in a
row without an accepted measurement the target counts as lost: the track is dropped and re-acquired from the
frame's best-scoring grasp.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter

log = logging.getLogger(__name__)

_DIM_X, _DIM_Z = 8, 6
# Measurement rows: x, y, c, s, w, h picked out of the state x, y, vx, vy, c, s, w, h.
_H = np.zeros((_DIM_Z, _DIM_X))
for _row, _col in enumerate((0, 1, 4, 5, 6, 7)):
    _H[_row, _col] = 1.0


@dataclass
class TrackerConfig:
    """Noise model, gate and loss rule of :class:`GraspTracker`."""

    pos_std_px: float = 4.0
    """Measurement noise of the detector's grasp centre (px)."""
    angle_std_rad: float = 0.1
    """Measurement noise of theta (rad); (cos 2theta, sin 2theta) then have about twice that."""
    size_std_px: float = 4.0
    """Measurement noise of w and h (px)."""
    accel_std_px_s2: float = 300.0
    """Process noise: white acceleration of the centre (px/s^2)."""
    angle_walk_std_per_s: float = 0.5
    """Process noise: random walk of (cos 2theta, sin 2theta) per second."""
    size_walk_std_px_per_s: float = 10.0
    """Process noise: random walk of w and h (px per second)."""
    init_speed_std_px_s: float = 200.0
    """Prior spread of the velocity when a track starts (px/s)."""
    gate_chi2: float = 22.46
    """Mahalanobis gate, squared (chi-square with 6 dof: 22.46 keeps 99.9 % of true measurements)."""
    max_misses: int = 5
    """Frames in a row without an accepted measurement after which the target is lost and re-acquired."""
    min_score: float = 0.0
    """Candidates scoring below this are ignored."""


def grasp_to_measurement(g: np.ndarray) -> np.ndarray:
    """``[..., >=5]`` grasps (x, y, w, h, theta, ...) -> ``[..., 6]`` measurements (x, y, c, s, w, h)."""
    g = np.asarray(g, dtype=np.float64)
    two = 2.0 * g[..., 4]
    return np.stack([g[..., 0], g[..., 1], np.cos(two), np.sin(two), g[..., 2], g[..., 3]], axis=-1)


def theta_from_doubled(c: float, s: float) -> float:
    """theta in [-pi/2, pi/2) from (cos 2theta, sin 2theta)."""
    theta = 0.5 * math.atan2(s, c)
    return -math.pi / 2 if theta >= math.pi / 2 else theta


class GraspTracker:
    """Follow one grasp through a stream: ``update(grasps, t)`` once per frame.

    ``status`` is "lost" (no track), "tracking" (this frame's measurement accepted) or "coasting" (the
    prediction alone, for at most ``max_misses - 1`` frames). Counters: ``n_rejected`` (gated-out frames),
    ``n_acquired`` (tracks started, the first one included).
    """

    def __init__(self, config: TrackerConfig | None = None):
        self.config = config or TrackerConfig()
        c = self.config
        self._R = np.diag([c.pos_std_px ** 2] * 2 + [(2.0 * c.angle_std_rad) ** 2] * 2
                          + [c.size_std_px ** 2] * 2)
        self.kf: KalmanFilter | None = None
        self.t: float | None = None
        self.score = 0.0
        self.misses = 0
        self.status = "lost"
        self.n_rejected = 0
        self.n_acquired = 0

    def reset(self) -> None:
        """Forget the target; the next frame with candidates starts a new track."""
        self.kf, self.t, self.misses, self.status = None, None, 0, "lost"

    def _start(self, g: np.ndarray, t: float) -> None:
        c = self.config
        kf = KalmanFilter(dim_x=_DIM_X, dim_z=_DIM_Z)
        z = grasp_to_measurement(g)
        kf.x = np.array([z[0], z[1], 0.0, 0.0, z[2], z[3], z[4], z[5]]).reshape(-1, 1)
        kf.H = _H.copy()
        kf.R = self._R.copy()
        kf.P = np.diag([c.pos_std_px ** 2] * 2 + [c.init_speed_std_px_s ** 2] * 2
                       + [(2.0 * c.angle_std_rad) ** 2] * 2 + [c.size_std_px ** 2] * 2)
        self.kf, self.t, self.score, self.misses, self.status = kf, t, float(g[5]), 0, "tracking"
        self.n_acquired += 1
        log.debug("grasp track started at (%.1f, %.1f)", z[0], z[1])

    def _predict(self, dt: float) -> None:
        c, kf = self.config, self.kf
        F = np.eye(_DIM_X)
        F[0, 2] = F[1, 3] = dt
        qa = c.accel_std_px_s2 ** 2
        Q = np.zeros((_DIM_X, _DIM_X))
        for p, v in ((0, 2), (1, 3)):
            Q[p, p] = qa * dt ** 4 / 4
            Q[p, v] = Q[v, p] = qa * dt ** 3 / 2
            Q[v, v] = qa * dt ** 2
        Q[4, 4] = Q[5, 5] = c.angle_walk_std_per_s ** 2 * dt
        Q[6, 6] = Q[7, 7] = c.size_walk_std_px_per_s ** 2 * dt
        kf.predict(F=F, Q=Q)

    def mahalanobis2(self, grasps: np.ndarray) -> np.ndarray:
        """Squared Mahalanobis distances ``[K]`` of candidate grasps ``[K, >=5]`` to the predicted measurement."""
        kf = self.kf
        y = grasp_to_measurement(grasps) - (kf.H @ kf.x).ravel()
        S = kf.H @ kf.P @ kf.H.T + kf.R
        return np.einsum("ki,ij,kj->k", y, np.linalg.inv(S), y)

    def current(self) -> np.ndarray | None:
        """The tracked grasp ``float32 [6]`` (x, y, w, h, theta, score), or None when lost."""
        if self.kf is None:
            return None
        x = self.kf.x.ravel()
        return np.array([x[0], x[1], x[6], x[7], theta_from_doubled(x[4], x[5]), self.score], dtype=np.float32)

    @property
    def velocity_px_s(self) -> np.ndarray | None:
        return None if self.kf is None else self.kf.x.ravel()[2:4].astype(np.float32)

    def update(self, grasps: np.ndarray | None, t: float) -> np.ndarray | None:
        """Advance to time ``t`` (s) with this frame's candidates ``[K, 6]`` (or None / empty: none found).

        Returns the tracked grasp ``float32 [6]`` (x, y, w, h, theta, score) or None when there is no track.
        """
        cand = np.zeros((0, 6)) if grasps is None else np.asarray(grasps, dtype=np.float64).reshape(-1, 6)
        cand = cand[np.isfinite(cand).all(axis=1) & (cand[:, 5] >= self.config.min_score)]
        if self.kf is None:
            if len(cand):
                self._start(cand[np.argmax(cand[:, 5])], t)
            return self.current()
        self._predict(max(0.0, t - self.t))
        self.t = t
        accepted = False
        if len(cand):
            d2 = self.mahalanobis2(cand)
            inside = np.flatnonzero(d2 <= self.config.gate_chi2)
            if len(inside):
                # The best-scoring candidate inside the gate: the model's choice, where it agrees with the
                # track. (Taking the nearest of many samples would pull the filter onto its own prediction.)
                best = inside[np.lexsort((d2[inside], -cand[inside, 5]))[0]]
                self.kf.update(grasp_to_measurement(cand[best]))
                self.score = float(cand[best, 5])
                accepted = True
            else:
                self.n_rejected += 1
        if accepted:
            self.misses, self.status = 0, "tracking"
            return self.current()
        self.misses += 1
        if self.misses >= self.config.max_misses:
            log.debug("grasp target lost after %d frames without a match", self.misses)
            self.reset()
            if len(cand):
                self._start(cand[np.argmax(cand[:, 5])], t)
            return self.current()
        self.status = "coasting"
        return self.current()
