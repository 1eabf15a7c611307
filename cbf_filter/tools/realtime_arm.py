"""The soak's arm on the wall clock (``cbf-filter soak --realtime``).

In simulated time every command acts for exactly one period. On a real,
loaded machine it acts from its publication until the next command is
published, and a command on the trajectory route comes to rest by its
validity. :class:`RealTime` runs the ticks on the wall clock and moves the
arm that way, checking the true clearance along the path it actually took.
"""
from __future__ import annotations

import math
import time

import numpy as np

from cbf_filter.core.command import ValidityProfile, command_start


def segment_truth(truth, placer, q: np.ndarray, step: np.ndarray, t: float, duration: float,
                  substeps: int, phases: np.ndarray | None = None) -> tuple[float, object]:
    """Smallest true clearance at ``substeps`` points of ``q + step·φ_s``
    (``φ_s = s/substeps``, or ``phases``), the obstacles placed at
    ``t + duration·s/substeps``; with the pair that attains it."""
    h_seg, seg_pair = math.inf, None
    for i in range(1, substeps + 1):
        if placer.moving:
            truth.update_placements(placer.at(t + duration * i / substeps))
        phi = i / substeps if phases is None else phases[i - 1]
        d = truth.pair_distances(q + step * phi)
        if d.size and d.min() < h_seg:
            h_seg, seg_pair = float(d.min()), truth.pairs[int(np.argmin(d))]
    return h_seg, seg_pair


class RealTime:
    """Ticks on the wall clock, and an arm that executes each command the way
    joint_trajectory_controller executes ``~/filtered_trajectory``: from the
    moment it is published until the next one is, along its
    :class:`~cbf_filter.core.command.ValidityProfile`, which starts at
    :func:`~cbf_filter.core.command.command_start` (its publication, at most
    one period after its tick started) and is at rest after the validity. A
    tick that starts late is not skipped: it starts now.

    Measured: ticks that started late, commands that reached rest before the
    next one arrived (``expired``), and the time a forward command controller
    *without* a watchdog would have executed a command past its validity
    (``would_outlive_s``: what the enforced routes prevent)."""

    def __init__(self, truth, cfg, substeps: int, wall0: float) -> None:
        self.truth, self.substeps, self.wall0, self.dt = truth, substeps, wall0, cfg.dt
        self.profile = ValidityProfile(cfg.horizon, cfg.dt)
        self.delay = cfg.start_delay
        self.u = None  # the active command, its tick start and publication (wall s)
        self.start = self.published = wall0
        self.now_t = 0.0
        self.worst: tuple[float, object] = (math.inf, None)
        self.late = self.expired = 0
        self.outlive = 0.0
        self.placer = None

    def wait(self, k: int) -> float:
        due = self.wall0 + k * self.dt
        now = time.perf_counter()
        if now < due:
            time.sleep(due - now)
        elif now - due > self.dt:
            self.late += 1
        self.tick_start = max(due, time.perf_counter())
        return self.tick_start - self.wall0

    def _run(self, q: np.ndarray, until: float) -> np.ndarray:
        """Execute the active command from where it stopped to ``until`` (wall s)."""
        if self.u is None or until <= self.published or self.placer is None:
            return q
        a, b = self.published - self.start, until - self.start
        fa, fb = float(self.profile.travel(a)), float(self.profile.travel(b))
        if fb > fa:
            phases = (np.array([float(self.profile.travel(a + (b - a) * i / self.substeps))
                                for i in range(1, self.substeps + 1)]) - fa)
            h = segment_truth(self.truth, self.placer, q, self.u, self.published - self.wall0,
                              until - self.published, self.substeps, phases)
            self.worst = min(self.worst, h, key=lambda x: x[0])
        self.published = until
        return q + self.u * (fb - fa)

    def before_step(self, q: np.ndarray, t: float) -> np.ndarray:
        return self._run(q, self.tick_start)

    def after_step(self, q: np.ndarray, u: np.ndarray, placer) -> np.ndarray:
        self.placer = placer
        now = time.perf_counter()
        q = self._run(q, now)
        if self.u is not None:
            held = now - self.start
            if held > self.profile.validity:  # the trajectory was at rest
                self.expired += 1
            # A held velocity command without a watchdog runs past its expiry T.
            self.outlive += max(0.0, held - self.profile.horizon)
        self.u, self.published = np.asarray(u, float).copy(), now
        self.start = command_start(self.tick_start, now, self.delay)
        return q

    def report(self) -> dict:
        return {"validity_s": self.profile.horizon, "late_ticks": self.late,
                "expired_before_next": self.expired, "would_outlive_s": self.outlive}
