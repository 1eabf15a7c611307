"""Fault injection (issue 7).

Part 1 — the core (``SafetyFilter.step``), faults injected with monkeypatch:
construction infeasible (a failed ``ConstructionResult``, NaN samples), an
exception deep in the method, OSQP failing (its solve reports no solution), the SOCP failing,
and a tick that overruns its period. In every failure: zero command, path
'fallback', a reason naming the fault, the fallback count goes up by one, and
the next normal tick is a normal tick again.

Part 2 — the running ``filter_node`` (real rclpy processes), below.
"""
from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from cbf_filter.core.methods.construction import BarrierBuilder, ConstructionResult
from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.paths import default_urdf
from cbf_filter.core.methods import qp as qp_module
from cbf_filter.core.methods.qp import ExactBarrierQP, QPResult
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter, obstacle_geometries
from cbf_filter.core.obstacles.scene import scene_from_dict

Q0 = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])


@pytest.fixture(scope="module")
def robot() -> Robot:
    return Robot.from_file(default_urdf())


@pytest.fixture(scope="module")
def near_scene(robot):
    """A ball 6 mm from the bracelet at Q0 (between the margin and the ball
    radius, so sampled_cbf has to build a barrier and linearized_sdf has rows)."""
    n = np.array([1.0, 0.0, 0.0])
    c = np.array(robot.frame_placement(Q0, "bracelet_link").translation) + 0.13 * n
    ob = {"name": "ball", "shape": "sphere", "radius": 0.05}
    for _ in range(4):
        ob["position"] = c.tolist()
        dm = DistanceModel(robot, obstacle_geometries(scene_from_dict({"obstacles": [ob]})))
        d = min(v for v, p in zip(dm.pair_distances(Q0), dm.pairs) if p.kind == "obstacle")
        c = c + n * (0.006 - d)
    ob["position"] = c.tolist()
    return {"obstacles": [ob]}


def _filter(robot, scene, **cfg) -> SafetyFilter:
    return SafetyFilter(robot, scene_from_dict(scene), FilterConfig(**cfg))


def _nominal(filt: SafetyFilter) -> np.ndarray:
    """A nominal that needs filtering at Q0 (full speed; sign chosen so the
    barrier is active)."""
    for s in (1.0, -1.0):
        u = s * 0.8 * filt.vmax
        ref = SafetyFilter(filt.robot, filt.scene, filt.config).step(Q0, u)
        if ref.path == "constructed" and ref.modified:
            return u
    raise AssertionError("no nominal makes the barrier active at Q0")


def _assert_fallback(filt: SafetyFilter, res, before: int, *words: str) -> None:
    assert res.path == "fallback", (res.path, res.reason)
    assert np.array_equal(res.u, np.zeros(filt.robot.n))
    assert np.all(np.isfinite(res.u))
    for w in words:
        assert w.lower() in res.reason.lower(), res.reason
    assert res.fallbacks == before + 1 == filt.fallbacks


def _assert_recovers(filt: SafetyFilter, u_nom: np.ndarray) -> None:
    before = filt.fallbacks
    res = filt.step(Q0, u_nom)
    assert res.path in ("constructed", "fast"), (res.path, res.reason)
    assert filt.fallbacks == before
    assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u) <= filt.vmax)
    assert np.linalg.norm(res.u) > 0


def test_construction_failure_falls_back_and_recovers(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    real = BarrierBuilder.build

    def infeasible(self, *a, **k):
        return ConstructionResult(None, "PrimalInfeasible (forced)", 0.1, 3, 1, 0, 0)

    monkeypatch.setattr(BarrierBuilder, "build", infeasible)
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "construction", "infeasible")
    res = filt.step(Q0, u)  # a second failing tick counts again
    _assert_fallback(filt, res, 1, "construction")
    monkeypatch.setattr(BarrierBuilder, "build", real)
    _assert_recovers(filt, u)


def _nan_batch(monkeypatch):
    real = DistanceModel.evaluate_rows  # every sample the sampled method evaluates

    def nan_batch(self, QP, *args, **kwargs):
        out = real(self, QP, *args, **kwargs)
        out[::7] = np.nan
        return out

    monkeypatch.setattr(DistanceModel, "evaluate_rows", nan_batch)


def test_nan_samples_fall_back_and_recover(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    _nan_batch(monkeypatch)
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0)
    monkeypatch.undo()
    _assert_recovers(filt, u)


def test_nan_samples_reason_names_the_fault(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    _nan_batch(monkeypatch)
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "construction", "non-finite")


def test_exception_inside_the_method_falls_back(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)

    def boom(self, *a, **k):
        raise RuntimeError("coal exploded")

    monkeypatch.setattr(DistanceModel, "evaluate_rows", boom)
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "RuntimeError", "coal exploded")
    monkeypatch.undo()
    _assert_recovers(filt, u)


def test_osqp_failure_falls_back(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene, method="linearized_sdf")
    u = _nominal(filt)
    qp, real = filt.method.qp, qp_module.solve_cold

    def fail(prob):  # the method's OSQP problem reports no solution; any other solves
        if prob is not qp._prob:
            return real(prob)
        return SimpleNamespace(info=SimpleNamespace(status="maximum iterations reached"), x=None)

    monkeypatch.setattr(qp_module, "solve_cold", fail)
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "qp", "OSQP", "maximum iterations")
    monkeypatch.undo()
    _assert_recovers(filt, u)


def test_socp_failure_falls_back(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    monkeypatch.setattr(ExactBarrierQP, "solve",
                        lambda self, *a, **k: QPResult(None, "SOCP MaxIterations", 1.0))
    res = filt.step(Q0, u)
    _assert_fallback(filt, res, 0, "qp", "SOCP", "MaxIterations")
    monkeypatch.undo()
    _assert_recovers(filt, u)


def test_socp_returning_nan_is_never_published(robot, near_scene, monkeypatch):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    monkeypatch.setattr(ExactBarrierQP, "solve",
                        lambda self, *a, **k: QPResult(np.full(7, np.nan), "solved", 1.0))
    res = filt.step(Q0, u)
    assert res.path == "fallback" and np.array_equal(res.u, np.zeros(7))
    assert filt.fallbacks == 1
    monkeypatch.undo()
    _assert_recovers(filt, u)


def test_overrun_tick_still_returns_a_valid_command(robot, near_scene, monkeypatch):
    """A distance call that takes 3 periods. The core has no notion of a
    deadline: it returns the (valid, filtered) command and reports the time
    in ``times['total']``; detecting the overrun is the node's job (see the
    node part and the report of issue 7). The report is of the tick itself:
    at least the stall, at most the call's wall time, and the next tick's
    report does not carry the stall over (whatever the machine's load)."""
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    period_ms = filt.config.dt * 1e3
    real = DistanceModel.pair_distances
    stalls = []

    def slow(self, q, **kw):
        stalls.append(q)
        time.sleep(3 * filt.config.dt)
        return real(self, q, **kw)

    def timed_step():
        t0 = time.perf_counter()
        res = filt.step(Q0, u)
        return res, (time.perf_counter() - t0) * 1e3

    monkeypatch.setattr(DistanceModel, "pair_distances", slow)
    res, wall_ms = timed_step()
    assert stalls, "the stalled distance call was not made"
    assert 3 * period_ms * len(stalls) <= res.times["total"] <= wall_ms
    assert np.all(np.isfinite(res.u)) and np.all(np.abs(res.u) <= filt.vmax)
    assert res.path in ("constructed", "fast", "fallback")
    monkeypatch.undo()
    n = len(stalls)
    res, wall_ms = timed_step()
    assert len(stalls) == n and res.times["total"] <= wall_ms


def test_invalid_inputs_count_as_fallbacks_and_recover(robot, near_scene):
    filt = _filter(robot, near_scene)
    u = _nominal(filt)
    cases = [(Q0, np.full(7, np.nan), "nominal"), (Q0, np.full(7, np.inf), "nominal"),
             (Q0, np.ones(6), "nominal"), (Q0, np.array([]), "nominal"),
             (np.full(7, np.nan), u, "joint positions"), (Q0[:3], u, "joint positions")]
    for k, (q, un, word) in enumerate(cases):
        res = filt.step(q, un)
        _assert_fallback(filt, res, k, word)
    res = filt.step(Q0, np.full(7, 1e308))  # finite but huge: clipped, not refused
    assert np.all(np.abs(res.u) <= filt.vmax) and np.all(np.isfinite(res.u))
    _assert_recovers(filt, u)


# =========================================================================
# Part 2 — the running filter_node (real rclpy processes).
#
# One filter_node process (module fixture) with a scene of one far ball; the
# test process is planner, arm and obstacle source at 100 Hz. Each test
# first establishes normal operation (fast path: the command is the nominal),
# injects one fault for a short window, checks every command published in it
# (finite, 7 values, within the velocity limits; zero where the input is
# refused or stale), looks for a diagnostic naming the fault, restores valid
# input and waits for normal operation again. Tests run in file order on the
# same process, so each one also checks recovery from the previous one.
# =========================================================================
import subprocess  # noqa: E402
from contextlib import contextmanager  # noqa: E402

import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from cbf_filter.core.filter.states import STATE_CODES  # noqa: E402
from cbf_filter.nodes.status import STATUS_FIELDS  # noqa: E402
from rosproc import EVENTUALLY, InputLoop, sphere_marker, start_node, stop_node  # noqa: E402

JOINTS = [f"joint_{i}" for i in range(1, 8)]
U_OK = np.array([0.05, -0.05, 0.05, 0.05, -0.05, 0.05, 0.05])
COL = {f: i for i, f in enumerate(STATUS_FIELDS)}
NORMAL = (STATE_CODES["fast"], STATE_CODES["constructed"])
REFUSED = (STATE_CODES["fallback"], STATE_CODES["stale"], STATE_CODES["invalid"])
SEEN = (STATE_CODES["fallback"], STATE_CODES["invalid"])  # a refused input's own states
STALE = (STATE_CODES["stale"],)
NODE_SCENE = """name: far_ball
frame: base_link
obstacles:
  - name: far_ball
    shape: sphere
    radius: 0.05
    position: [-0.5, -0.6, 1.1]
"""
FAULT_WINDOW = 0.6  # s


def _start_filter(tmp_path, *ros_args: str, tag: str = "") -> subprocess.Popen:
    return start_node(tmp_path, "filter_node", *ros_args, tag=tag)


class Driver(InputLoop):
    """Planner + arm + obstacle source for one filter_node, and its observer."""

    def __init__(self, node, executor, robot: Robot, prefix: str = "/filter_node") -> None:
        super().__init__(node, executor)
        self.prefix = prefix
        self.vmax = robot.velocity
        self.pub_q = node.create_publisher(JointState, "joint_states", 10)
        self.pub_u = node.create_publisher(Float64MultiArray, "filter_node/nominal_command", 10)
        self.pub_obs = node.create_publisher(MarkerArray, "obstacles", 10)
        self.pub_traj = node.create_publisher(JointTrajectory, "filter_node/nominal_trajectory",
                                              10)
        self.cmds: list[tuple[float, np.ndarray]] = []
        self.status: list[tuple[float, np.ndarray]] = []
        self.diag: list[tuple[float, str, dict]] = []
        node.create_subscription(Float64MultiArray, "filter_node/filtered_command",
                                 lambda m: self.cmds.append((time.monotonic(), np.array(m.data))),
                                 100)
        node.create_subscription(Float64MultiArray, "filter_node/status",
                                 lambda m: self.status.append((time.monotonic(), np.array(m.data))),
                                 100)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 100)
        self.params = node.create_client(SetParameters, "filter_node/set_parameters")
        self.reset()

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            if s.name.startswith(self.prefix + ":"):
                self.diag.append((time.monotonic(), s.message,
                                  {kv.key: kv.value for kv in s.values}))

    # -- inputs
    def reset(self) -> None:
        self.q = Q0.copy()
        self.names = list(JOINTS)
        self.u: list[float] | None = list(U_OK)
        self.send_q = True
        self.stamp_fn = None  # None: now
        self.q_fn = None  # None: self.q in every message
        self.traj_fn = None  # a nominal trajectory to send with every state, or None
        self._next = 0.0

    def state_msg(self) -> JointState:
        q = self.q_fn() if self.q_fn else self.q
        msg = JointState(name=list(self.names), position=[float(v) for v in q])
        msg.header.stamp = (self.stamp_fn() if self.stamp_fn else
                            self.node.get_clock().now().to_msg())
        return msg

    def publish_inputs(self) -> None:
        if self.send_q:
            self.pub_q.publish(self.state_msg())
        if self.u is not None:
            self.pub_u.publish(Float64MultiArray(data=[float(v) for v in self.u]))
        if self.traj_fn is not None:
            self.pub_traj.publish(self.traj_fn())

    def markers(self, *ms: Marker) -> None:
        self.pub_obs.publish(MarkerArray(markers=list(ms)))

    # -- checks
    def normal(self, timeout: float = 10.0, hold: float = 0.2) -> None:
        """Valid inputs; wait until the ticks have been in a normal state with
        the command U_OK for ``hold`` s on end (one such tick may still be on
        the last test's inputs: a loaded node reads its queue late)."""
        self.reset()
        k = len(self.status)

        def held() -> bool:
            if not (self.cmds and np.allclose(self.cmds[-1][1], U_OK, atol=1e-12)):
                return False
            j = len(self.status)
            while j > k and self.status[j - 1][1][COL["state"]] in NORMAL:
                j -= 1
            run = self.status[j:]
            return bool(run) and run[-1][0] - run[0][0] >= hold
        ok = self.wait(held, timeout)
        assert ok, f"no recovery: last status {self.status[-1] if self.status else None}, " \
                   f"last diag {self.diag[-1][1] if self.diag else None}"

    def mark(self) -> tuple[int, int, int]:
        return len(self.cmds), len(self.status), len(self.diag)

    def check_outputs(self, since: tuple[int, int, int]) -> list[np.ndarray]:
        cmds = [u for _, u in self.cmds[since[0]:]]
        assert cmds, "no command published during the fault"
        for u in cmds:
            assert u.shape == (7,), u
            assert np.all(np.isfinite(u)), u
            assert np.all(np.abs(u) <= self.vmax + 1e-9), u
        return cmds

    def check_zero_after(self, since: tuple[int, int, int], window: float,
                         seen: tuple[int, ...] = SEEN) -> None:
        """Once the node has seen the fault (its first status after ``since``
        in a state of ``seen``; waited for, however loaded the machine), every
        later status is a refused/stale/fallback state and every later command
        is zero, over at least half a window of the node's statuses (the fault
        persists). ``seen`` is the fault's own state: on a loaded machine a
        tick may be ``stale`` (a late joint state) before the fault arrives, so
        a stale fault is seen at the start of the last run of refused states
        (which must then last half a window)."""
        def first_refused():
            rows = list(enumerate(self.status[since[1]:], since[1]))
            if seen == STALE:  # the last run of refused states (a loaded node goes stale
                # for a tick or two before the fault as well)
                ok = [k for k, (_, s) in rows if int(s[COL["state"]]) not in REFUSED]
                rows = rows[ok[-1] + 1 - since[1]:] if ok else rows
            return next(((t, k) for k, (t, s) in rows if int(s[COL["state"]]) in seen), None)

        assert self.wait(lambda: first_refused() is not None, 30.0), \
            [int(s[COL["state"]]) for _, s in self.status[since[1]:]][-20:]
        t_seen, k = first_refused()
        assert self.wait(lambda: self.status[-1][0] > t_seen + 0.5 * window, 30.0), "no status"
        states = [int(s[COL["state"]]) for _, s in self.status[k:]]
        assert all(st in REFUSED for st in states), runs(states)
        late = [u for t, u in self.cmds[since[0]:] if t > t_seen]
        assert late, "no command after the node saw the fault"
        assert all(np.all(u == 0.0) for u in late), [u for u in late if np.any(u)][:3]

    def diag_names(self, since: tuple[int, int, int], *words: str) -> str:
        """A diagnostic message (or value) published in the window names the fault."""
        texts = [m + " " + " ".join(f"{k}={v}" for k, v in vals.items())
                 for _, m, vals in self.diag[since[2]:]]
        for text in texts:
            if all(w.lower() in text.lower() for w in words):
                return text
        raise AssertionError(f"no diagnostic naming {words}; got {texts[-5:]}")


@pytest.fixture(scope="module")
def node_scene_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("faults") / "far_ball.yaml"
    p.write_text(NODE_SCENE)
    return p


@pytest.fixture(scope="module")
def filter_proc(node_scene_file, tmp_path_factory):
    # tick_budget 0 (no deadline): what these tests check is the input path; on a
    # loaded machine the deadline's answer (zero when the tick starts late) would
    # hide it. The deadline has its own tests (test_deadline, test_validity_nodes).
    p = _start_filter(tmp_path_factory.mktemp("faultlog"), "-p", f"scene_file:={node_scene_file}",
                      "-p", "tick_budget:=0.0")
    yield p
    stop_node(p)  # clean shutdown is test_nodes.py's business (10 000 markers may wedge it)


@pytest.fixture(scope="module")
def drv(filter_proc, robot):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("fault_driver", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    d = Driver(node, ex, robot)
    d.proc = filter_proc
    d.normal(timeout=30.0)  # start-up (imports, robot, scene)
    yield d
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def runs(states: list[int]) -> str:
    """``[4, 4, 5, 0]`` as ``'stale x2, invalid, fast'`` (a failure message that shows them all)."""
    names = {v: k for k, v in STATE_CODES.items()}
    out: list[list] = []
    for st in states:
        if out and out[-1][0] == st:
            out[-1][1] += 1
        else:
            out.append([st, 1])
    return ", ".join(names.get(st, str(st)) + (f" x{n}" if n > 1 else "") for st, n in out)


def _alive(d: Driver) -> None:
    assert d.proc.poll() is None, f"filter_node died with code {d.proc.returncode}"


def fault(d: Driver, inject, *words: str, zero: bool = True, window: float = FAULT_WINDOW,
          restore=None, seen: tuple[int, ...] = SEEN):
    d.normal()
    since = d.mark()
    try:
        inject(d)
        d.spin(window)
        _alive(d)
        d.check_outputs(since)
        if zero:
            d.check_zero_after(since, window, seen)
        text = d.diag_names(since, *words) if words else None
    finally:  # also after a failed check: the next test starts from valid inputs
        if restore is not None:
            restore(d)
    d.normal()
    return text


# ------------------------------------------------------------ nominal command
@pytest.mark.parametrize("values,words", [
    ([math.nan] * 7, ("nominal", "nan")),
    ([0.0, 0.0, math.inf, 0.0, 0.0, 0.0, 0.0], ("nominal", "inf")),
    ([-math.inf] * 7, ("nominal", "-inf")),
    ([0.1] * 6, ("nominal", "6 values")),
    ([], ("nominal", "0 values")),
], ids=["nan", "inf", "-inf", "wrong_length", "empty"])
def test_node_nominal_refused(drv, values, words):
    def inject(d):
        d.u = values
    fault(drv, inject, *words)


def test_node_nominal_huge_stays_within_limits(drv):
    def inject(d):
        d.u = [1e308, -1e308, 0.0, 0.0, 0.0, 0.0, 1e308]
    fault(drv, inject, zero=False)


def test_node_nominal_huge_is_refused(drv):
    """|u_j| above max_nominal_factor (10) x the URDF limit: refused, not clipped."""
    def inject(d):
        d.u = [1e308, -1e308, 0.0, 0.0, 0.0, 0.0, 1e308]
    fault(drv, inject, "nominal", "joint_1", "1e+308", "max_nominal_factor")


def test_node_nominal_above_limit_but_plausible_is_clipped(drv):
    """2x the velocity limit is within the plausibility bound: filtered and
    clipped to the limit (check_outputs), never refused."""
    def inject(d):
        d.u = list(2.0 * d.vmax)
    drv.normal()  # (the window starts after the last test's fault is over)
    since = drv.mark()
    fault(drv, inject, zero=False)
    states = {int(s[COL["state"]]) for _, s in drv.status[since[1]:]}
    assert STATE_CODES["invalid"] not in states, states


def test_node_nominal_burst_10khz(drv):
    """1000 valid nominals in ~0.1 s: the node keeps ticking (not stalled by the queue),
    every output within the limits, no crash."""
    drv.normal()
    since = drv.mark()
    rng = np.random.default_rng(3)
    t0 = time.monotonic()
    for i in range(1000):
        drv.pub_u.publish(Float64MultiArray(data=list(rng.uniform(-0.5, 0.5, 7) * drv.vmax)))
        if i % 50 == 0:
            drv.pub_q.publish(drv.state_msg())
            drv.ex.spin_once(timeout_sec=0.0)
    burst_s = time.monotonic() - t0
    drv.spin(0.5)
    _alive(drv)
    cmds = drv.check_outputs(since)
    span = drv.cmds[-1][0] - drv.cmds[since[0]][0]
    # it keeps ticking (not one tick per queued message): 100 Hz on an idle
    # machine, 29 Hz seen beside the cloud loop's camera; a stalled tick gives ~0
    assert len(cmds) >= 0.1 * 100 * span, (len(cmds), span, burst_s)
    drv.normal()


def test_node_nominal_silence(drv):
    def inject(d):
        d.u = None
    fault(drv, inject, "nominal command", "old", seen=STALE)


# ---------------------------------------------------------------- joint_states
def test_node_state_missing_joint(drv):
    def inject(d):
        d.names = [j for j in JOINTS if j != "joint_3"]
        d.q = np.delete(Q0, 2)
    fault(drv, inject, "missing joint", "joint_3")


def test_node_state_duplicate_names(drv):
    def inject(d):
        d.names = JOINTS + ["joint_2"]
        d.q = np.append(Q0, 2.0)
    fault(drv, inject, "duplicate", "joint_2")


def test_node_state_nan_position(drv):
    def inject(d):
        d.q = Q0.copy()
        d.q[3] = math.nan
    fault(drv, inject, "joint_4", "nan")


def test_node_state_stamps_backwards(drv):
    """Stamps running back 10 ms a message from now: refused as older than the
    last accepted one (invalid) while they are near this clock, then stale
    for their offset (more than max_state_age behind it)."""
    base, count = [0], [0]

    def stamp():
        count[0] += 1
        ns = base[0] - count[0] * 10_000_000
        from builtin_interfaces.msg import Time
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def inject(d):
        base[0] = d.node.get_clock().now().nanoseconds
        d.stamp_fn = stamp
    fault(drv, inject, "joint state stamp", "older")


def test_node_state_on_a_restarted_clock_is_stale_with_its_offset(drv):
    """A publisher that restarts its clock 5 s back (stamps advancing from
    there) is not on this node's clock: stale with the offset for as long as
    it lasts (no silent re-basing: docs/safety.md#clocks), normal again on
    the first state back on this clock."""
    def stamp():
        from builtin_interfaces.msg import Time
        ns = drv.node.get_clock().now().nanoseconds - 5_000_000_000
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def inject(d):
        d.stamp_fn = stamp
    fault(drv, inject, "joint_states stamped 5.0", "s behind this clock", seen=STALE)


def test_node_state_stream_stops(drv):
    def inject(d):
        d.send_q = False
    fault(drv, inject, "joint state", "old", seen=STALE)


def test_node_state_frozen_stamps(drv):
    """The same stamp re-sent (a hung driver or relay) is no new measurement:
    stale after command_timeout, and the diagnostic says the stream is frozen."""
    def inject(d):
        frozen = d.node.get_clock().now().to_msg()  # newer than any accepted so far
        d.stamp_fn = lambda: frozen
    fault(drv, inject, "joint state", "frozen", seen=STALE)


@pytest.mark.parametrize("late_ms", [80, 300])
def test_node_state_delivered_late_is_stale(drv, late_ms):
    """Joint states that arrive 80 or 300 ms after their stamps (an overloaded
    machine or link): within command_timeout by arrival, but the last command
    no longer predicts where the arm is; refused as stale past max_state_age
    (50 ms) behind this clock, also when the delay is beyond command_timeout
    (100 ms)."""
    last = [0]

    def stamp():  # a queue building up: stamps still advance (1 ms a message until late_ms)
        from builtin_interfaces.msg import Time
        ns = max(drv.node.get_clock().now().nanoseconds - late_ms * 1_000_000,
                 last[0] + 1_000_000)
        last[0] = ns
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def inject(d):
        last[0] = d.node.get_clock().now().nanoseconds  # (at or after the last stamp sent)
        d.stamp_fn = stamp
    fault(drv, inject, "joint_states stamped", "behind this clock", "max_state_age", seen=STALE)


def _one_jump(d: Driver):
    """The next joint state 1 rad off on joint_1, then none (``Driver.q_fn``):
    the baseline stays Q0 (3 consistent messages would move it there, and a
    loaded node may read all 3 between two ticks: JointStateGate's unit test
    has that rule)."""
    def jumped():
        d.send_q = False  # this message, then silence
        q = Q0.copy()
        q[0] += 1.0
        return q
    d.q_fn = jumped


def test_node_state_jump_outputs_valid(drv):
    fault(drv, _one_jump, zero=False)


def test_node_state_jump_is_diagnosed(drv):
    """1 rad in 10 ms: refused (zero, a diagnostic naming the joint and the
    jump), then stale (no state follows)."""
    drv.normal()
    since = drv.mark()
    fault(drv, _one_jump, "jump", "joint_1", "+1.000 rad")
    states = [int(s[COL["state"]]) for _, s in drv.status[since[1]:]]
    assert STATE_CODES["invalid"] in states, runs(states)


# ------------------------------------------------------------------- obstacles
def _marker(mid: int, mtype=Marker.SPHERE, scale=(0.1, 0.1, 0.1), pos=(-0.5, 0.6, 1.1),
            frame="base_link", action=Marker.ADD, ns="faults") -> Marker:
    return sphere_marker(mid, pos, scale, frame, action, mtype, ns)


def _delete(mid: int):
    return lambda d: d.markers(_marker(mid, action=Marker.DELETE))


@pytest.mark.parametrize("mid,kw,words", [
    (1, {"mtype": Marker.ARROW}, ("faults/1", "type")),
    (2, {"scale": (0.0, 0.0, 0.0)}, ("faults/2", "scale")),
    (3, {"scale": (-0.1, 0.1, 0.1)}, ("faults/3", "scale")),
    (4, {"scale": (math.nan, 0.1, 0.1)}, ("faults/4", "scale")),
    (5, {"frame": "world"}, ("faults/5", "frame")),
], ids=["unknown_type", "zero_scale", "negative_scale", "nan_scale", "other_frame"])
def test_node_marker_refused(drv, mid, kw, words):
    """A refused marker makes the node stop (it cannot know what is there)
    until the marker is deleted or replaced by a valid one."""
    fault(drv, lambda d: d.markers(_marker(mid, **kw)), *words, restore=_delete(mid))


def test_node_marker_refused_then_replaced(drv):
    def restore(d):
        d.markers(_marker(6))  # the same key, now valid
        d.spin(0.2)
        d.markers(_marker(6, action=Marker.DELETE))
    fault(drv, lambda d: d.markers(_marker(6, scale=(0.0, 0.1, 0.1))), "faults/6", "scale",
          restore=restore)


def _clearance_marker(robot, mid: int, clearance: float, radius: float = 0.05) -> Marker:
    n = np.array([1.0, 0.0, 0.0])
    c = np.array(robot.frame_placement(Q0, "bracelet_link").translation) + 0.13 * n
    ob = {"name": "m", "shape": "sphere", "radius": radius}
    for _ in range(4):
        ob["position"] = c.tolist()
        dm = DistanceModel(robot, obstacle_geometries(scene_from_dict({"obstacles": [ob]})))
        d = min(v for v, p in zip(dm.pair_distances(Q0), dm.pairs) if p.kind == "obstacle")
        c = c + n * (clearance - d)
    return _marker(mid, scale=(2 * radius,) * 3, pos=c)


def test_node_robot_in_collision(drv, robot):
    """A ball 2 cm into the bracelet: only commands that increase the clearance,
    or zero."""
    dm = DistanceModel(robot)
    m = _clearance_marker(robot, 20, -0.02)
    drv.normal()
    since = drv.mark()
    drv.markers(m)
    drv.spin(FAULT_WINDOW)
    _alive(drv)
    cmds = drv.check_outputs(since)
    hs = [s[COL["h"]] for _, s in drv.status[since[1]:]]
    assert min(hs) < 0, hs
    scene = scene_from_dict({"obstacles": [{"name": "m", "shape": "sphere", "radius": 0.05,
                                            "position": [m.pose.position.x, m.pose.position.y,
                                                         m.pose.position.z]}]})
    dm = DistanceModel(robot, obstacle_geometries(scene))
    h0 = dm.h(Q0)
    for u in cmds[len(cmds) // 3:]:
        assert np.all(u == 0) or dm.h(Q0 + u * 0.01) >= h0 - 1e-4, u
    drv.diag_names(since, "h_m=-")
    _delete(20)(drv)
    drv.normal()


def test_node_fallback_reason_in_log(drv, robot):
    """A fallback (a ball 2 cm into the bracelet, the nominal pushing on) is
    in the node's log at WARN with the reason diagnostics give."""
    m = _clearance_marker(robot, 21, -0.02)
    drv.normal()
    since = drv.mark()
    drv.markers(m)
    fallback = STATE_CODES["fallback"]
    assert drv.wait(lambda: any(s[COL["state"]] == fallback for _, s in drv.status[since[1]:]),
                    5.0), "no fallback"
    assert drv.wait(lambda: any(v.get("state") == "fallback" for _, _, v in drv.diag[since[2]:]),
                    5.0)
    reason = next(v["reason"] for _, _, v in drv.diag[since[2]:] if v.get("state") == "fallback")
    stem = reason.split(":")[0]  # the reason's kind, before its numbers
    log = drv.proc.log

    def logged():
        return [ln for ln in log.read_text().splitlines() if "fallback" in ln and stem in ln]
    assert drv.wait(logged, 5.0), (reason, log.read_text()[-2000:])
    assert all(ln.startswith("[WARN]") for ln in logged()), logged()
    _delete(21)(drv)
    drv.normal()


def test_node_deleteall_mid_run(drv, robot):
    # 3.5 mm against the node's 3 mm margin: the samples of a slow nominal
    # (ball scaled to 10 %) reach below the margin on every tick, so the
    # barrier is being built when the obstacles go. (At 6 mm only a wider
    # ball did, e.g. a 30 ms horizon after late ticks: timing-dependent.)
    drv.normal()
    drv.markers(_clearance_marker(robot, 30, 0.0035))
    assert drv.wait(lambda: drv.status and drv.status[-1][1][COL["state"]] == STATE_CODES[
        "constructed"], 3.0), drv.status[-1]
    since = drv.mark()
    drv.markers(_marker(0, action=Marker.DELETEALL, ns="faults"))
    drv.spin(0.3)
    drv.check_outputs(since)
    drv.normal()
    assert any(vals.get("obstacles") == "1" for _, _, vals in drv.diag[since[2]:]), \
        [vals.get("obstacles") for _, _, vals in drv.diag[since[2]:]]


# ------------------------------------------------------------------ parameters
def test_node_runtime_parameters_refused(drv):
    drv.normal()
    for name, value, word in [("kappa", -1.0, "kappa"), ("velocity_scale", 2.0, "velocity_scale"),
                              ("samples", -3, "samples"), ("method", "bogus", "method"),
                              ("margin", 0.5, "margin")]:
        res = drv.set_params(**{name: value})
        assert not res[0].successful, (name, value)
        assert word in res[0].reason, res[0].reason
        _alive(drv)
    drv.normal()
    # a valid change is taken and bounds the output at once; then back
    assert drv.set_params(velocity_scale=0.5)[0].successful
    since = drv.mark()
    drv.u = list(2 * drv.vmax)
    drv.spin(0.3)
    late = [u for _, u in drv.cmds[since[0]:]][5:]
    assert late and all(np.all(np.abs(u) <= 0.5 * drv.vmax + 1e-9) for u in late)
    # back up is loosening: refused (no allow_runtime_relaxation); U_OK is within both
    res = drv.set_params(velocity_scale=1.0)
    assert not res[0].successful and "'velocity_scale'" in res[0].reason, res[0].reason
    drv.normal()


@pytest.mark.parametrize("arg,name", [
    ("rate_hz:=0.0", "rate_hz"), ("kappa:=-1.0", "kappa"), ("risk:=1.5", "risk"),
    ("samples:=-3", "samples"), ("method:=bogus", "method"), ("margin:=-0.01", "margin"),
])
def test_node_startup_parameter_out_of_range(tmp_path, arg, name):
    p = _start_filter(tmp_path, "-p", arg, tag=name)
    try:
        rc = p.wait(60)
    except subprocess.TimeoutExpired:
        rc = None
    stop_node(p)
    text = (tmp_path / f"filter_node{name}.log").read_text()
    assert rc not in (None, 0), f"filter_node started with {arg}: {text[-500:]}"
    lines = [ln for ln in text.splitlines() if "error" in ln.lower()]
    assert len(lines) == 1 and f"'{name}'" in lines[0], text[-800:]
    assert "Traceback" not in text


def _many(n: int, ns: str = "many") -> list[Marker]:
    return [_marker(1000 + i, scale=(0.02, 0.02, 0.02),
                    pos=(3.0 + 0.05 * (i % 100), 3.0 + 0.05 * (i // 100), 2.0), ns=ns)
            for i in range(n)]


def test_node_ten_thousand_markers_refused(drv):
    """10 000 markers (max_obstacles 256): the MarkerArray is refused as a
    whole, quickly; zero until the next accepted obstacle message (here
    DELETEALL of the namespace), the scene_file's ball stays."""
    data = serialize_message(MarkerArray(markers=_many(10000)))  # ~1 s in Python

    def inject(d):
        d.pub_obs.publish(data)

    def restore(d):
        d.markers(_marker(0, action=Marker.DELETEALL, ns="many"))
        assert d.wait(lambda: d.status[-1][1][COL["state"]] in NORMAL, EVENTUALLY), d.status[-1]

    since = drv.mark()
    fault(drv, inject, "10000 markers", "max_obstacles 256", "refused as a whole",
          restore=restore)
    counts = {vals.get("obstacles") for _, _, vals in drv.diag[since[2]:]}
    assert counts == {"1"}, counts


# Alone: a 1 kHz filter that overruns on purpose, whose recovery after DELETEALL is
# waited for 3 s; beside a second worker its joint states arrived more than
# max_state_age late and it stayed stale (failed twice in the two-worker part).
@pytest.mark.alone
def test_node_overrun_many_obstacles_and_shutdown(tmp_path, node_scene_file, robot, drv):
    """A filter at 1 kHz with 256 obstacles overruns its period: the
    diagnostics count it and say so; the node still commands within the
    limits, recovers after DELETEALL and exits on SIGINT within 5 s."""
    p = _start_filter(tmp_path, "-r", "__ns:=/ovr", "-p", f"scene_file:={node_scene_file}",
                      "-p", "rate_hz:=1000.0", tag="ovr")
    try:
        with driver_in(drv.node.context, "/ovr", robot, p) as d:
            _overruns_counted(d)
    finally:
        t0 = time.monotonic()
        rc = stop_node(p)
        took = time.monotonic() - t0
    assert rc == 0 and took < 5.0, (rc, took)
    assert "Traceback" not in (tmp_path / "filter_nodeovr.log").read_text()


def _overruns_counted(d: Driver) -> None:
    """256 obstacles at 1 kHz: overruns in the diagnostics, outputs valid, recovery."""
    d.normal(timeout=30.0)
    since = d.mark()
    d.markers(*_many(255))  # + the scene_file's ball = max_obstacles
    assert d.wait(lambda: d.diag and d.diag[-1][2].get("obstacles") == "256", 10.0), \
        d.diag[-1:]
    k = len(d.diag)
    assert d.wait(lambda: any("overran" in m for _, m, _ in d.diag[k:]), 5.0), \
        [m for _, m, _ in d.diag[k:]][-3:]
    last = d.diag[-1][2]
    assert int(last["overruns"]) > 0 and float(last["last_overrun_ms"]) > 1.0, last
    d.diag_names((0, 0, k), "tick overran its period", "period 1 ms", "obstacles=256")
    d.spin(0.5)
    d.check_outputs(since)
    d.markers(_marker(0, action=Marker.DELETEALL, ns="many"))
    assert d.wait(lambda: d.diag[-1][2].get("obstacles") == "1", EVENTUALLY), d.diag[-1:]
    d.normal(timeout=3.0)
    _alive(d)


@contextmanager
def driver_in(ctx, ns: str, robot: Robot, proc: subprocess.Popen):
    """A :class:`Driver` in namespace ``ns`` (for the filter_node ``proc``
    started there), on the rclpy context ``ctx``: ``with driver_in(...) as d``."""
    node = rclpy.create_node(f"{ns.strip('/')}_driver", namespace=ns, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        d = Driver(node, ex, robot, prefix=f"{ns}/filter_node")
        d.proc = proc
        yield d
    finally:
        ex.shutdown()
        node.destroy_node()
