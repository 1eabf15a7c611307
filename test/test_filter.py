"""SafetyFilter: fast path, invalid input, closed loop where passthrough
collides, determinism, parameter validation."""
from pathlib import Path

import numpy as np
import pytest

from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter, obstacle_geometries
from cbf_filter.core.obstacles.scene import Obstacle, Pose, Scene, load_scene

ROOT = Path(__file__).resolve().parent.parent
Q0 = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])
Q1 = np.array([0.9, 0.6, 3.14, -1.8, 0.0, 0.96, 1.57])
DT = 0.01


@pytest.fixture(scope="module")
def robot():
    return Robot.from_file(ROOT / "urdf" / "gen3.urdf")


@pytest.fixture(scope="module")
def one_ball():
    return load_scene(ROOT / "config" / "scenes" / "one_ball.yaml")


def _far_scene():
    return Scene(obstacles=[Obstacle(name="far", shape="sphere", radius=0.1,
                                     pose=Pose.from_xyz_rpy((4.0, 0.0, 0.5)))])


def test_fast_path_returns_nominal_untouched(robot):
    f = SafetyFilter(robot, _far_scene(), FilterConfig())
    u_nom = np.array([0.1, -0.2, 0.3, 0.05, -0.4, 0.2, 0.123456789])
    r = f.step(Q0, u_nom)
    assert r.path == "fast"
    assert np.array_equal(r.u, u_nom)
    assert not r.modified and r.fallbacks == 0
    assert np.isfinite(r.h) and r.h > 0  # (the closest pair at home is a self pair)


def _closed_loop(robot, scene, cfg, ticks=600):
    f = SafetyFilter(robot, scene, cfg)
    dm = DistanceModel(robot, obstacle_geometries(scene))
    q = Q0.copy()
    hmin, paths, us = np.inf, {}, []
    for k in range(ticks):
        u_nom = np.clip(2.0 * (Q1 - q), -robot.velocity, robot.velocity)
        r = f.step(q, u_nom, k * DT)
        assert np.all(np.isfinite(r.u)) and np.all(np.abs(r.u) <= robot.velocity + 1e-12)
        paths[r.path] = paths.get(r.path, 0) + 1
        for s in range(1, 11):  # true clearance between ticks
            hmin = min(hmin, dm.h(q + r.u * DT * s / 10))
        us.append(r.u.copy())
        q = q + r.u * DT
    return q, hmin, paths, np.array(us)


def test_closed_loop_passthrough_collides_sampled_cbf_does_not(robot, one_ball):
    q, hmin, paths, _ = _closed_loop(robot, one_ball, FilterConfig(method="passthrough"))
    assert hmin < 0, "the scene must make the nominal collide"
    assert np.abs(q - Q1).max() < 0.02
    q, hmin, paths, _ = _closed_loop(robot, one_ball, FilterConfig(method="sampled_cbf", seed=3))
    assert hmin >= 0, hmin
    assert np.abs(q - Q1).max() < 0.02, (q, paths)
    # A fallback tick (zero velocity) is allowed where no step survives the
    # step check: a QP step can dip into the ball half-way while both its ends
    # are clear, and the rebuilt steps can stay short of the margin.
    assert paths.get("constructed", 0) > 0 and paths.get("fallback", 0) <= 2, paths


def test_closed_loop_linearized_sdf_runs(robot, one_ball):
    q, hmin, paths, _ = _closed_loop(robot, one_ball, FilterConfig(method="linearized_sdf"), 300)
    assert paths.get("constructed", 0) > 0
    assert np.all(np.isfinite(q))


def test_determinism_for_a_fixed_seed(robot, one_ball):
    cfg = FilterConfig(method="sampled_cbf", seed=11)
    _, _, _, a = _closed_loop(robot, one_ball, cfg, 250)
    _, _, _, b = _closed_loop(robot, one_ball, cfg, 250)
    assert np.array_equal(a, b)


def test_a_tick_depends_on_its_time_not_on_the_ticks_before(robot, one_ball):
    """The sampler is keyed by the tick's time: a filter that starts at tick
    k (refilter of a bag that begins late) computes tick k exactly as one
    that ran ticks 0..k-1 before it, on constructed ticks too."""
    cfg = FilterConfig(method="sampled_cbf", seed=5)
    f = SafetyFilter(robot, one_ball, cfg)
    q, rows = Q0.copy(), []
    for k in range(250):
        u_nom = np.clip(2.0 * (Q1 - q), -robot.velocity, robot.velocity)
        r = f.step(q, u_nom, k * DT)
        rows.append((q.copy(), u_nom, k * DT, r.path, r.u.copy()))
        q = q + r.u * DT
    built = [row for row in rows if row[3] == "constructed"]
    assert len(built) >= 5
    for qk, uk, tk, _, u in built[::max(1, len(built) // 5)]:
        fresh = SafetyFilter(robot, one_ball, cfg)
        assert np.array_equal(fresh.step(qk, uk, tk).u, u)
    # A different time draws other samples (and a repeated one continues the stream).
    from cbf_filter.core.methods.sampling import BallSampler
    s = BallSampler(7, 5)
    a = s.unit(50, 0.5).copy()
    assert not np.array_equal(s.unit(50, 0.5), a)
    assert np.array_equal(BallSampler(7, 5).unit(50, 0.5), a)
    assert not np.array_equal(BallSampler(7, 5).unit(50, 0.51), a)
    assert not np.array_equal(BallSampler(7, 6).unit(50, 0.5), a)


@pytest.mark.parametrize("q,u,what", [
    (np.full(7, np.nan), np.zeros(7), "joint positions"),
    (np.zeros(6), np.zeros(7), "joint positions"),
    (Q0, np.array([0, 0, np.inf, 0, 0, 0, 0]), "nominal"),
    (Q0, np.zeros(8), "nominal"),
])
def test_invalid_input_gives_zero_with_reason(robot, one_ball, q, u, what):
    f = SafetyFilter(robot, one_ball)
    r = f.step(q, u)
    assert r.path == "fallback"
    assert np.array_equal(r.u, np.zeros(7))
    assert what in r.reason and "invalid" in r.reason
    assert r.fallbacks == 1


@pytest.mark.parametrize("field,value", [
    ("kappa", -1.0), ("rate_hz", 0.0), ("risk", 1.5), ("margin", float("nan")),
    ("method", "magic"), ("samples", -3), ("structure", "round"), ("velocity_scale", 2.0),
])
def test_update_config_validation_names_the_field(robot, field, value):
    f = SafetyFilter(robot, _far_scene())
    before = f.config
    with pytest.raises(ValueError) as e:
        f.update_config(**{field: value})
    assert str(e.value).startswith(field)
    assert f.config is before  # unchanged


def test_update_config_unknown_and_valid(robot):
    f = SafetyFilter(robot, _far_scene())
    with pytest.raises(ValueError, match="nonsense"):
        f.update_config(nonsense=1)
    f.update_config(risk=0.1, method="linearized_sdf")
    assert f.config.risk == 0.1 and f.samples == 750
    assert f.method.name == "linearized_sdf"


def test_closest_pair_is_the_one_at_q_not_at_a_sample(robot, one_ball):
    """After a tick that sampled (the samples reuse the distance results), the
    reported closest pair and its nearest points are those at q itself."""
    f = SafetyFilter(robot, one_ball, FilterConfig())
    q = np.array(one_ball.start) + 0.33 * (np.array(one_ball.waypoints[0]) - np.array(one_ball.start))
    r = f.step(q, np.clip(2.0 * (np.array(one_ball.waypoints[0]) - q), -robot.velocity, robot.velocity))
    assert r.path in ("constructed", "fallback")  # it did sample
    ref = DistanceModel(robot, obstacle_geometries(one_ball)).report(q)
    assert r.closest.h == pytest.approx(ref.h, abs=1e-12)
    assert r.closest.label == ref.label
    np.testing.assert_allclose(r.closest.point_a, ref.point_a, atol=1e-9)
    np.testing.assert_allclose(r.closest.point_b, ref.point_b, atol=1e-9)


def _constructed_end_points(robot, scene, cfg, ticks=400):
    """Closed loop towards Q1; for every constructed tick the true clearance
    at the end point q + u·dt (an independent distance model)."""
    f = SafetyFilter(robot, scene, cfg)
    dm = DistanceModel(robot, obstacle_geometries(scene))
    q, ends = Q0.copy(), []
    for k in range(ticks):
        r = f.step(q, np.clip(2.0 * (Q1 - q), -robot.velocity, robot.velocity), k * DT)
        if r.path == "constructed":
            ends.append((dm.h(q + r.u * DT), r.end_h, r.h))
        q = q + r.u * DT
    return np.array(ends)


def test_end_point_is_verified(robot, one_ball):
    """The QP puts the end point on the edge of the barrier's set, where the
    samples say least. With verification every constructed command's end
    point keeps at least verify_fraction × margin (or the clearance the state
    had), and the reported end_h is that exact clearance. (N = 40: few
    samples make the gaps between them, and the check's work, visible.)"""
    cfg = FilterConfig(seed=3, samples=40)
    ends = _constructed_end_points(robot, one_ball, cfg)
    assert len(ends) > 50
    np.testing.assert_allclose(ends[:, 0], ends[:, 1], atol=1e-9)
    need = np.minimum(cfg.verify_fraction * cfg.margin, ends[:, 2])
    assert np.all(ends[:, 0] >= need - 1e-9), ends[ends[:, 0] < need - 1e-9]
    # Not vacuous: without it some end points do fall short.
    raw = _constructed_end_points(robot, one_ball, FilterConfig(seed=3, samples=40, verify_rounds=0,
                                                                 verify_fraction=0.0))
    assert np.any(raw[:, 0] < cfg.verify_fraction * cfg.margin)


def test_moving_obstacle_pairs_keep_its_travel(robot):
    """A ball swinging into the arm standing still (zero nominal): the pair
    offset holds its travel over moving_clearance_time, the filter moves the
    arm out of the way, and the true clearance never goes below zero."""
    from cbf_filter.core.obstacles.scene import LinearOscillation

    wrist = robot.frame_placement(Q0, "bracelet_link").translation.copy()
    axis = np.array([1.0, 0.0, 0.0])
    # ±8 cm at 0.4 Hz (peak 0.2 m/s), from 23 cm out to 7 cm from the bracelet.
    scene = Scene(obstacles=[Obstacle(
        name="ball", shape="sphere", radius=0.04,
        pose=Pose.from_xyz_rpy(tuple(wrist + 0.15 * axis)),
        motion=LinearOscillation(axis, 0.08, 0.4, np.pi / 2))])
    truth = DistanceModel(robot, obstacle_geometries(scene))
    standing = []
    for t in np.arange(0, 3.0, DT):
        truth.update_placements([o.pose_at(t).to_se3() for o in scene.obstacles])
        standing.append(truth.h(Q0))
    assert standing[0] > 0.03 and min(standing) < 0  # a stopped arm is hit
    cfg = FilterConfig(seed=1)
    f = SafetyFilter(robot, scene, cfg)
    off = f.distance.offset
    ball = np.array([p.name_b == "ball" for p in f.distance.pairs])
    speed = scene.obstacles[0].max_speed()
    np.testing.assert_allclose(off[ball], speed * (cfg.moving_clearance_time + cfg.dt))
    assert np.all(off[~ball] == 0)
    q, hmin, moved = Q0.copy(), np.inf, 0
    for k in range(300):
        t = k * DT
        r = f.step(q, np.zeros(robot.n), t)
        assert np.all(np.isfinite(r.u)) and np.all(np.abs(r.u) <= robot.velocity + 1e-12)
        moved += bool(np.any(r.u))
        for s in (0.5, 1.0):
            truth.update_placements([o.pose_at(t + s * DT).to_se3() for o in scene.obstacles])
            hmin = min(hmin, truth.h(q + r.u * DT * s))
        q = q + r.u * DT
    assert moved > 0
    assert hmin > 0, hmin


def _swing_check(tmp_path, obstacle_radius_out: float):
    """SampledCBF._check_step for a 0.2 rad swing of the link sphere past a
    small ball at half the swing, ``obstacle_radius_out`` from the axis."""
    from cbf_filter.core.methods.construction import ConstructionConfig
    from cbf_filter.core.methods.api import TickInput
    from cbf_filter.core.methods.sampled_cbf import SampledCBF

    from tinyrobot import TINY  # (its cube, 0.5 m the other way, stays far from the ball)

    p = tmp_path / "tiny.urdf"
    p.write_text(TINY)
    robot = Robot.from_file(p)
    c = obstacle_radius_out * np.array([np.cos(0.1), np.sin(0.1), 0.0])
    dm = DistanceModel(robot, obstacle_geometries(Scene(obstacles=[
        Obstacle(name="pin", shape="sphere", radius=0.01, pose=Pose.from_xyz_rpy(tuple(c)))])))
    m = SampledCBF(dm, 20, 0.05, 100.0, 0, ConstructionConfig())
    q, u, dt = np.zeros(1), np.array([1.0]), 0.2
    d_c = dm.pair_distances(q)
    x = TickInput(q, u, np.array([-1.0]), np.array([1.0]), dt, 0.2, 0.001, d_c)
    calls = []
    real = m._h_at
    m._h_at = lambda *a: calls.append(a[2].copy()) or real(*a)
    h, y = m._check_step(x, dm.candidate_pairs(d_c, 0.2), float(d_c.min()), u)
    truth = [dm.h(np.array([s * 0.2])) for s in np.linspace(0, 1, 201)]
    return h, y, calls, truth


def test_step_through_a_corner_is_caught(tmp_path):
    """Both ends of the step are clear (8.8 mm) but the straight swing passes
    through the ball (−5 mm at half way): the end point alone would pass, the
    step check finds the dip and names the point."""
    h, y, calls, truth = _swing_check(tmp_path, 0.605)
    assert truth[0] > 0.008 and truth[-1] > 0.008 and min(truth) < -0.004
    assert h < 0.0
    assert y[0] == pytest.approx(0.5, abs=0.26)  # the halving that found it (unit-ball coords)
    assert len(calls) >= 2  # the end point, then at least one point inside


def test_clear_step_needs_only_the_end_point(tmp_path):
    """The same swing 60 mm further out: the motion bound covers the inside
    and the step costs one query (its end point)."""
    h, y, calls, truth = _swing_check(tmp_path, 0.75)
    assert min(truth) > 0.02
    assert h == pytest.approx(truth[-1], abs=1e-9)
    assert len(calls) == 1


def test_lazy_rows_change_no_command():
    """SampledCBF evaluates only the samples its decisions need; with every
    sample evaluated up front (lazy_rows False, the previous behaviour) the
    same ticks give bit for bit the same commands, paths and barriers."""
    import copy

    from cbf_filter.core.methods.sampled_cbf import SampledCBF
    from cbf_filter.core.paths import scene_path

    scene = load_scene(scene_path("window"))
    robot = Robot.from_file(Path(__file__).resolve().parents[1] / "urdf" / "gen3.urdf")
    filt = SafetyFilter(robot, scene, FilterConfig(margin=0.0015))
    m = filt.method
    assert isinstance(m, SampledCBF)
    captured = []
    real = SampledCBF.compute

    def keep(self, x):
        captured.append(copy.deepcopy(x))
        return real(self, x)

    q = np.array(scene.waypoints[2], float)
    m.compute = keep.__get__(m)
    for k in range(6):
        filt.step(q + 0.01 * np.sin(np.arange(7) + k), np.full(7, 0.3) * (-1) ** k, 0.01 * k)
    del m.compute
    built = 0
    for x in captured:
        outs = []
        for lazy in (True, False):
            m.lazy_rows = lazy
            m.sampler.reseed(m.sampler.seed)
            outs.append(m.compute(copy.deepcopy(x)))
        a, b = outs
        assert a.path == b.path and a.reason == b.reason
        if a.u is not None:
            np.testing.assert_array_equal(a.u, b.u)
        if a.barrier is not None:
            built += 1
            np.testing.assert_array_equal(a.barrier.H, b.barrier.H)
    m.lazy_rows = True
    assert built > 0


def test_contact_away_direction():
    """SampledCBF.contact_away: the closest pairs' normalised gradients,
    weighted towards the closest; None when they cancel (a slot)."""
    from cbf_filter.core.methods.sampled_cbf import SampledCBF

    g1, g2 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0])
    ell = 0.01
    one = SampledCBF.contact_away(np.array([0.002]), g1[None, :] * 3.0, ell)
    np.testing.assert_allclose(one, g1)
    # The farther pair (10 ℓ·0.2 further away) barely counts: e^-10 of the weight.
    near = SampledCBF.contact_away(np.array([0.002, 0.002 + 2 * ell]), np.vstack([g1, g2]), ell)
    assert near @ g1 > 0.9999
    even = SampledCBF.contact_away(np.array([0.002, 0.002]), np.vstack([g1, g2]), ell)
    np.testing.assert_allclose(even, np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0))
    # Two walls pushing opposite ways give no direction: the caller fits the samples.
    assert SampledCBF.contact_away(np.array([0.002, 0.002]), np.vstack([g1, -g1]), ell) is None
    assert SampledCBF.contact_away(np.array([0.002]), np.zeros((1, 3)), ell) is None


def test_away_from_contacts_inside_the_margin(robot, one_ball):
    """Inside the margin the target aims along the way out. From the
    contacts (default) it is the same direction as the samples' least-squares
    fit in a one-ball scene, and the tick builds a barrier whose end point
    passes the exact check, with a command close to the fitted variant's."""
    from cbf_filter.core.methods.basis import aligned_basis
    from cbf_filter.core.methods.sampled_cbf import SampledCBF

    cfg = FilterConfig(margin=0.037)  # h(Q0) = 36.6 mm: inside the margin
    u_nom = 0.3 * (Q1 - Q0) / np.linalg.norm(Q1 - Q0)
    seen, real = {}, SampledCBF._target

    def spy(self, x, Y, h_hat, h_c, normals, away=None):
        seen[self.away_from] = away if away is not None else \
            aligned_basis(Y, h_hat)[:, 0]
        return real(self, x, Y, h_hat, h_c, normals, away)

    out = {}
    for mode in ("contacts", "samples"):
        f = SafetyFilter(robot, one_ball, cfg)
        assert f.distance.h(Q0) < cfg.margin
        f.method.away_from = mode
        f.method._target = spy.__get__(f.method)
        out[mode] = f.step(Q0, u_nom, 0.0)
        assert out[mode].path == "constructed", out[mode].reason
        assert out[mode].end_h >= cfg.verify_fraction * cfg.margin
    assert seen["contacts"] @ seen["samples"] > 0.99
    assert np.linalg.norm(out["contacts"].u - out["samples"].u) < 5e-3


def test_rebuild_overshoot_accepts_in_fewer_rounds():
    """A rebuild's new row enters with its clearance less the shortfall
    (rebuild_overshoot 1, default): on window ticks that rebuild, fewer
    rounds in all than with the exact value (0), none turned into a failure,
    and every end point accepted as such passes the exact check."""
    import copy

    from cbf_filter.core.methods.sampled_cbf import SampledCBF
    from cbf_filter.core.paths import scene_path

    scene = load_scene(scene_path("window"))
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    cfg = FilterConfig(margin=0.0015)
    filt = SafetyFilter(robot, scene, cfg)
    m = filt.method
    assert m.rebuild_overshoot == 1.0
    caught, real = [], SampledCBF.compute

    def keep(self, x):
        out = real(self, x)
        if out.verify_rounds:
            caught.append(copy.deepcopy(x))
        return out

    m.compute = keep.__get__(m)
    for w in scene.waypoints:
        for k in range(12):
            filt.step(np.array(w, float) + 0.01 * np.sin(np.arange(7) + k),
                      np.full(7, 0.3) * (-1) ** k, 0.01 * k)
    del m.compute
    assert len(caught) >= 5
    rounds = {0.0: 0, 1.0: 0}
    for x in caught:
        outs = {}
        for o in rounds:
            m.rebuild_overshoot = o
            m.sampler.reseed(m.sampler.seed)  # the tick's own samples again
            outs[o] = m.compute(copy.deepcopy(x))
            rounds[o] += outs[o].verify_rounds
        if outs[0.0].path == "constructed":
            assert outs[1.0].path == "constructed", outs[1.0].reason
        b = outs[1.0]
        if b.path == "constructed" and "step" not in b.reason and "no closer" not in b.reason:
            assert b.end_h >= cfg.verify_fraction * x.margin
    m.rebuild_overshoot = 1.0
    assert rounds[1.0] < rounds[0.0]

def test_every_checked_field_is_a_field_and_only_free_fields_are_unchecked():
    from dataclasses import fields as dc_fields

    from cbf_filter.core.filter.safety_filter import FILTER_CHECKS
    names = [f.name for f in dc_fields(FilterConfig)]
    assert set(FILTER_CHECKS) <= set(names)
    # any value of their type: the seed, e in Lemma 3 (sample_count checks it), two switches;
    # the per-joint lists, which validate() checks itself
    assert set(names) - set(FILTER_CHECKS) == {"seed", "risk_dim", "predict_state", "cbf_rows",
                                               "reuse_barrier", "acceleration", "jerk"}
    for name in ("acceleration", "jerk"):
        with pytest.raises(ValueError, match=f"^{name}: "):
            FilterConfig(**{"acceleration": (1.0,), name: (1.0, -2.0)}).validate()
    assert list(FILTER_CHECKS) == [n for n in names if n in FILTER_CHECKS]  # checked in field order


@pytest.mark.parametrize("field,value,accepted", [
    ("risk", 0.999, True), ("risk", 1.0, False), ("risk", 0.0, False),
    ("velocity_scale", 1.0, True), ("velocity_scale", 0.0, False),
    ("samples", 0, True), ("samples", 1, True), ("samples", 100000, True), ("samples", 100001, False),
    ("samples", 5.0, False), ("verify_rounds", 20, True), ("verify_rounds", 21, False),
    ("min_ball_scale", True, False), ("verify_fraction", 0, True), ("margin", 0.0, True),
    ("margin", float("inf"), False), ("latency_factor", 1.0, True), ("latency_factor", 0.99, False),
    ("command_validity", 0.0, True), ("command_validity", 0.01, True),
    ("command_validity", 0.009, False), ("command_validity", 1.01, False),
    ("method", "linearized_sdf", True), ("method", 3, False),
])
def test_checks_table_bounds(field, value, accepted):
    cfg = FilterConfig(**{field: value})
    if accepted:
        assert cfg.validate() is cfg
    else:
        with pytest.raises(ValueError, match=f"^{field}: must be "):
            cfg.validate()


def test_check_descriptions():
    from cbf_filter.core.methods.checks import Choice, Number
    assert Number(lo=0.0, hi=1.0, lo_open=True).describe() == "a finite number in (0, 1]"
    assert Number(lo=1, hi=100000, integer=True, zero=True).describe() == \
        "0 or an integer in [1, 100000]"
    assert Number(lo=0.0).describe() == "a finite number >= 0"
    assert Choice(("zero", "recover")).describe() == "one of zero, recover"
