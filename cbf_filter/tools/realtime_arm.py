"""The soak's arm on the wall clock (``cbf-filter soak --realtime``).

In simulated time every command acts for exactly one period. On a real,
loaded machine a command on the trajectory route acts from its stamp (its
tick's start plus ``start_delay``) until the next one's, and comes to rest
by its validity. :class:`RealTime` runs the ticks on the wall clock and moves the
arm that way, checking the true clearance along the path it actually took.
"""
from __future__ import annotations

import math
import time

import numpy as np

from cbf_filter.core.filter.command import ValidityProfile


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
    joint_trajectory_controller executes ``~/filtered_trajectory``: the
    trajectory of a tick that started at ``t`` is stamped ``t + D``
    (``FilterConfig.start_delay``), the one before runs until that stamp,
    and each runs along its :class:`~cbf_filter.core.filter.command.ValidityProfile`
    (at rest after the validity). A tick that publishes after its own stamp
    sends zero (the node's ``late``). A tick that starts late is not
    skipped: it starts now.

    Measured: ticks that started late, commands sent as zero because they
    were late (``zeroed``), commands that reached rest before the next one
    started (``expired``), and the time a forward command controller
    *without* a watchdog would have executed a command past its validity
    (``would_outlive_s``: what the enforced routes prevent)."""

    def __init__(self, truth, cfg, substeps: int, wall0: float) -> None:
        self.truth, self.substeps, self.wall0, self.dt = truth, substeps, wall0, cfg.dt
        self.profile = ValidityProfile(cfg.horizon, cfg.dt)
        self.delay = cfg.start_delay
        self.plan: list[tuple[float, np.ndarray]] = []  # (start, u) on the wall clock, oldest first
        self.done = wall0  # the arm has executed the plan up to here (wall s)
        self.tick_start = wall0
        self.worst: tuple[float, object] = (math.inf, None)
        self.late = self.expired = self.zeroed = 0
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

    def _segment(self, q: np.ndarray, start: float, u: np.ndarray, a: float, b: float
                 ) -> np.ndarray:
        """Command ``(start, u)`` over ``[a, b]``: the true clearance along it, and the arm after."""
        fa, fb = float(self.profile.travel(a - start)), float(self.profile.travel(b - start))
        if fb > fa and self.placer is not None:
            phases = (np.array([float(self.profile.travel(a - start + (b - a) * i / self.substeps))
                                for i in range(1, self.substeps + 1)]) - fa)
            h = segment_truth(self.truth, self.placer, q, u, a - self.wall0, b - a,
                              self.substeps, phases)
            self.worst = min(self.worst, h, key=lambda x: x[0])
        return q + u * (fb - fa)

    def _run(self, q: np.ndarray, until: float) -> np.ndarray:
        """Execute the plan from where the arm stopped to ``until`` (wall s):
        each command from its start until the next one's."""
        for i, (start, u) in enumerate(self.plan):
            end = self.plan[i + 1][0] if i + 1 < len(self.plan) else math.inf
            a, b = max(self.done, start), min(until, end)
            if b > a:
                q = self._segment(q, start, u, a, b)
        self.done = max(self.done, until)
        while len(self.plan) > 1 and self.plan[1][0] <= self.done:
            del self.plan[0]  # (replaced before what is still to run)
        return q

    def before_step(self, q: np.ndarray, t: float) -> np.ndarray:
        return self._run(q, self.tick_start)

    def send(self, u: np.ndarray) -> np.ndarray:
        """The tick's command as sent: stamped ``tick start + D``; zero when
        it is published after that (returned, for the filter's plan)."""
        now, start = time.perf_counter(), self.tick_start + self.delay
        u = np.asarray(u, float).copy()
        if now > start:
            self.zeroed += 1
            u = np.zeros_like(u)
        if self.plan:
            prev = self.plan[-1][0]
            if start - prev > self.profile.validity:  # it was at rest before this one
                self.expired += 1
            # A held velocity command without a watchdog runs past its expiry T.
            self.outlive += max(0.0, start - prev - self.profile.horizon)
        self.plan.append((start, u))
        return u

    def after_step(self, q: np.ndarray, u: np.ndarray, placer) -> np.ndarray:
        self.placer = placer
        return self._run(q, time.perf_counter())

    def report(self) -> dict:
        return {"validity_s": self.profile.horizon, "late_ticks": self.late,
                "zeroed_late": self.zeroed, "expired_before_next": self.expired,
                "would_outlive_s": self.outlive}
