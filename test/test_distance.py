"""DistanceModel: analytic signed distances, batch == brute force, Lipschitz
bound of the pruning, gradients vs finite differences."""
import math
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

from cbf_filter.core.distance.model import DistanceModel, ObstacleGeometry
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.filter.safety_filter import obstacle_geometries
from cbf_filter.core.obstacles.scene import load_scene
from tinyrobot import TINY

ROOT = Path(__file__).resolve().parent.parent

@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    p = tmp_path_factory.mktemp("tiny") / "tiny.urdf"
    p.write_text(TINY)
    return Robot.from_file(p)


def _pose(xyz, R=None):
    return pin.SE3(np.eye(3) if R is None else R, np.asarray(xyz, float))


def _body_distance(robot, obstacle, q, kind):
    """Signed distance of the tiny robot's sphere (kind 'sphere') or box body to one obstacle."""
    dm = DistanceModel(robot, [obstacle])
    d = dm.pair_distances(np.atleast_1d(q))
    cls = coal.Sphere if kind == "sphere" else coal.Box
    k = [i for i, p in enumerate(dm.pairs) if isinstance(robot.bodies[p.body_a].geometry, cls)]
    assert len(k) == 1
    return float(d[k[0]]), dm


def _box_point_distance(c, half, p):
    """Distance from point p to an axis-aligned box (0 inside)."""
    return float(np.linalg.norm(np.maximum(np.abs(p - c) - half, 0.0)))


def test_tiny_robot_bodies(tiny):
    assert tiny.n == 1 and len(tiny.bodies) == 2
    assert all(b.joint == 0 for b in tiny.bodies)


@pytest.mark.parametrize("q", [0.0, 0.7, math.pi / 2, -2.0])
def test_sphere_sphere(tiny, q):
    c = 0.5 * np.array([math.cos(q), math.sin(q), 0.0])
    o = np.array([1.5, 0.3, 0.2])
    d, dm = _body_distance(tiny, ObstacleGeometry("s", coal.Sphere(0.2), _pose(o)), q, "sphere")
    assert d == pytest.approx(np.linalg.norm(o - c) - 0.3, abs=1e-7)
    rep = dm.report(np.array([q]))
    assert rep.h == pytest.approx(min(d, rep.h), abs=0)


@pytest.mark.parametrize("q", [0.0, 0.4, -0.6])
def test_sphere_box(tiny, q):
    c = 0.5 * np.array([math.cos(q), math.sin(q), 0.0])
    o, half = np.array([1.0, 0.3, 0.05]), np.array([0.2, 0.15, 0.1])
    d, _ = _body_distance(tiny, ObstacleGeometry("b", coal.Box(*(2 * half)), _pose(o)), q, "sphere")
    assert d == pytest.approx(_box_point_distance(o, half, c) - 0.1, abs=1e-7)


def test_sphere_box_rotated(tiny):
    # A box turned 90° about z: its x/y extents swap.
    o, half = np.array([0.0, 0.8, 0.0]), np.array([0.05, 0.2, 0.3])  # in its own frame
    R = pin.utils.rotate("z", math.pi / 2)
    q = math.pi / 2  # sphere centre at (0, 0.5, 0)
    d, _ = _body_distance(tiny, ObstacleGeometry("b", coal.Box(*(2 * half)), _pose(o, R)), q, "sphere")
    # world half extents (0.2, 0.05, 0.3): face at y = 0.75
    assert d == pytest.approx(0.75 - 0.5 - 0.1, abs=1e-7)


@pytest.mark.parametrize("case", ["along_z", "along_y", "diagonal"])
def test_capsule_box(tiny, case):
    # Robot cube at q = 0 spans [-0.6, -0.4] x [-0.1, 0.1] x [-0.1, 0.1].
    r, L = 0.05, 0.4
    if case == "along_z":  # axis x = -0.9, z ∈ [-0.2, 0.2]
        pose, expect = _pose([-0.9, 0, 0]), 0.3 - r
    elif case == "along_y":  # axis along y, y ∈ [0.2, 0.6] above the top face y = 0.1
        pose, expect = _pose([-0.5, 0.4, 0.0], pin.utils.rotate("x", math.pi / 2)), 0.1 - r
    else:  # axis along z through x = -0.3, y = 0.3: nearest is the box edge (-0.4, 0.1)
        pose, expect = _pose([-0.3, 0.3, 0.0]), math.hypot(0.1, 0.2) - r
    d, _ = _body_distance(tiny, ObstacleGeometry("c", coal.Capsule(r, L), pose), 0.0, "box")
    assert d == pytest.approx(expect, abs=1e-6)


def test_penetrating_sphere_sphere(tiny):
    o = np.array([0.6, 0.0, 0.0])  # centres 0.1 apart, radii 0.1 + 0.2
    d, _ = _body_distance(tiny, ObstacleGeometry("s", coal.Sphere(0.2), _pose(o)), 0.0, "sphere")
    assert d == pytest.approx(-0.2, abs=1e-6)


def test_penetrating_sphere_box(tiny):
    # box face at x = 0.55, sphere centre at 0.5 with radius 0.1: depth 0.05
    o, half = np.array([0.75, 0.0, 0.0]), np.array([0.2, 0.3, 0.3])
    d, _ = _body_distance(tiny, ObstacleGeometry("b", coal.Box(*(2 * half)), _pose(o)), 0.0, "sphere")
    assert d == pytest.approx(-0.05, abs=1e-5)


def test_penetrating_capsule_box(tiny):
    # capsule axis along x at z = 0.13 over the cube's top face z = 0.1: depth 0.02
    pose = _pose([-0.5, 0.0, 0.13], pin.utils.rotate("y", math.pi / 2))
    d, _ = _body_distance(tiny, ObstacleGeometry("c", coal.Capsule(0.05, 0.4), pose), 0.0, "box")
    assert d == pytest.approx(-0.02, abs=1e-5)


def test_h_is_min_over_obstacles(tiny):
    obs = [ObstacleGeometry("far", coal.Sphere(0.1), _pose([3, 0, 0])),
           ObstacleGeometry("near", coal.Sphere(0.1), _pose([0.5, 0.45, 0]))]
    dm = DistanceModel(tiny, obs)
    rep = dm.report(np.array([0.0]))
    assert rep.h == pytest.approx(0.45 - 0.2, abs=1e-7)
    assert rep.pair.name_b == "near"
    assert np.linalg.norm(rep.point_a - [0.5, 0.1, 0]) < 1e-6
    assert np.linalg.norm(rep.point_b - [0.5, 0.35, 0]) < 1e-6


# ------------------------------------------------------------------- Gen3
@pytest.fixture(scope="module")
def gen3_dm():
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    scene = load_scene(ROOT / "config" / "scenes" / "example_min.yaml")
    obs = obstacle_geometries(scene) + [
        ObstacleGeometry("ball2", coal.Sphere(0.06), _pose([0.3, 0.25, 0.6])),
        ObstacleGeometry("slab", coal.Box(0.3, 0.05, 0.4), _pose([-0.4, 0.1, 0.5])),
    ]
    return DistanceModel(robot, obs)


def _configs(robot, rng, count):
    lo = np.where(np.isfinite(robot.lower), robot.lower, -math.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, math.pi)
    return rng.uniform(lo, hi, (count, robot.n))


def test_gen3_has_self_and_obstacle_pairs(gen3_dm):
    kinds = {p.kind for p in gen3_dm.pairs}
    assert kinds == {"self", "obstacle"}
    assert all(p.lipschitz > 0 for p in gen3_dm.pairs)


def test_batch_equals_brute_force_exactly(gen3_dm):
    dm, rng = gen3_dm, np.random.default_rng(7)
    home = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])
    centres = np.vstack([home, _configs(dm.robot, rng, 11)])
    pruned_any = False
    for i, qc in enumerate(centres):
        radius = [0.02, 0.1, 0.3][i % 3]
        Y = rng.standard_normal((40, 7))
        Y *= (rng.random(40) ** (1 / 7) / np.linalg.norm(Y, axis=1))[:, None]
        Q = qc + radius * Y
        d_c = dm.pair_distances(qc)
        mask = dm.candidate_pairs(d_c, radius)
        pruned_any |= not mask.all()
        fast = dm.batch(Q, mask)
        full = dm.batch(Q)
        ref = dm.batch_brute_force(Q)
        assert np.array_equal(fast, ref), np.abs(fast - ref).max()
        assert np.array_equal(full, ref)
        assert np.min(ref) >= dm.lower_bound(d_c, radius) - 1e-12
    assert pruned_any, "the test should exercise the pruning"
    # order independence: the same configuration gives the same value after others
    q = centres[3]
    assert dm.batch(q[None])[0] == dm.batch(np.vstack([centres[5], q]))[1]


@pytest.mark.parametrize("cap", [False, True])
def test_batch_lazy_equals_brute_force_in_the_window(cap):
    """The lazy batch (per-sample bounds: joint-space Σρ|Δq| and the bodies'
    displacement from batched kinematics) is exactly the all-pairs minimum
    where it is below the cap, and ≥ the cap elsewhere; the same with the
    displacement bound switched off. Cluttered scene, wrist in the window,
    so that most pairs are pruned per sample."""
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    scene = load_scene(ROOT / "config" / "scenes" / "window.yaml")
    dm = DistanceModel(robot, obstacle_geometries(scene))
    q = np.array(scene.waypoints[2], float)
    rng = np.random.default_rng(5)
    r = 0.035
    Y = rng.standard_normal((120, 7))
    Y *= (rng.random(120) ** (1 / 7) / np.linalg.norm(Y, axis=1))[:, None]
    Q = q + r * Y
    d_c = dm.pair_distances(q)
    cand = dm.candidate_pairs(d_c, r)
    ref = np.array([np.min(dm.pair_distances(x)) for x in Q])
    # a cap with samples on both sides of it
    caps = np.median(ref) + 0.002 * (1 - np.sum(Y * Y, axis=1)) if cap else None
    for chain in (dm._chain, None):
        dm._chain = chain
        h = dm.batch_lazy(Q, q, d_c, cand, caps)
        if caps is None:
            np.testing.assert_array_equal(h, ref)
        else:
            below = ref < caps
            np.testing.assert_array_equal(h[below], ref[below])
            assert np.all(h[~below] >= caps[~below])
            assert below.any() and (~below).any()


def _ball(rng, q, r, N):
    Y = rng.standard_normal((N, len(q)))
    Y *= (rng.random(N) ** (1 / len(q)) / np.linalg.norm(Y, axis=1))[:, None]
    return q + r * Y


@pytest.mark.parametrize("scene_name,waypoint,radius", [
    ("window", 2, 0.035), ("window", 1, 0.1), ("shelf_left", 2, 0.02), ("shelf_right", 1, 0.05)])
def test_pair_bounds_are_lower_bounds(scene_name, waypoint, radius):
    """The motion bounds of batch_lazy (contact normal + support shift, or
    the bodies' displacement) never exceed a pair's true distance at any
    sample, every pair of the scene (self pairs included), and are tighter
    than the joint-space bound for most sample-pairs."""
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    scene = load_scene(ROOT / "config" / "scenes" / f"{scene_name}.yaml")
    dm = DistanceModel(robot, obstacle_geometries(scene))
    q = np.array(scene.waypoints[waypoint], float)
    Q = _ball(np.random.default_rng(waypoint), q, radius, 150)
    d_c = dm.pair_distances(q)
    ids = np.arange(len(dm.pairs))
    LB = dm._pair_bounds(Q, q, d_c, ids)
    D = np.array([dm.pair_distances(x) for x in Q])
    assert np.all(LB <= D), float(np.max(LB - D))
    rho = d_c[None, :] - dm.motion_bound(Q - q, ids)
    assert np.mean(LB > rho) > 0.8
    assert {dm.pairs[k].kind for k in ids} == {"self", "obstacle"}



def test_pair_bounds_reuse_the_tick_query_only_while_it_is_current():
    """_pair_bounds reads the centre's contact normals off the last
    pair_distances when that query was at the centre and nothing moved or
    queried since; the bounds are then bit for bit the recomputed ones, and
    after another query, an obstacle move or a query elsewhere they are
    recomputed (still lower bounds of the new distances)."""
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    scene = load_scene(ROOT / "config" / "scenes" / "window.yaml")
    dm = DistanceModel(robot, obstacle_geometries(scene))
    q = np.array(scene.waypoints[2], float)
    Q = _ball(np.random.default_rng(3), q, 0.035, 60)
    ids = np.arange(len(dm.pairs))
    d_c = dm.pair_distances(q)
    reused = dm._pair_bounds(Q, q, d_c, ids)
    assert dm._full_at is not None  # (the tick's query was still current)
    dm.pair_gradients(q + 0.05, ids[:3])  # another query: the results are not q's any more
    assert dm._full_at is None
    np.testing.assert_array_equal(dm._pair_bounds(Q, q, d_c, ids), reused)
    dm.pair_distances(q + 0.05)  # a full query elsewhere: not used for q
    np.testing.assert_array_equal(dm._pair_bounds(Q, q, d_c, ids), reused)
    moved = [o.placement.copy() for o in obstacle_geometries(scene)]
    for M in moved:
        M.translation = M.translation + np.array([0.0, 0.0, 0.01])
    dm.pair_distances(q)
    dm.update_placements(moved)  # the obstacles moved after the query
    assert dm._full_at is None
    d_m = dm.pair_distances(q)
    LB = dm._pair_bounds(Q, q, d_m, ids)
    assert np.all(LB <= np.array([dm.pair_distances(x) for x in Q]))

def test_lipschitz_bound(gen3_dm):
    dm, rng = gen3_dm, np.random.default_rng(11)
    L = np.array([p.lipschitz for p in dm.pairs])
    worst = 0.0
    for qc in _configs(dm.robot, rng, 25):
        d0 = dm.pair_distances(qc)
        for radius in (0.01, 0.1, 0.5):
            step = rng.standard_normal(7)
            q = qc + radius * rng.random() * step / np.linalg.norm(step)
            d1 = dm.pair_distances(q)
            ratio = np.abs(d1 - d0) / (L * np.linalg.norm(q - qc))
            worst = max(worst, float(ratio.max()))
            assert np.all(np.abs(d1 - d0) <= L * np.linalg.norm(q - qc) + 1e-9)
    assert worst > 0.05  # the bound is not vacuous


def _fd_errors(dm, rng, count=8, eps=1e-4):
    errs = []
    for q in _configs(dm.robot, rng, count):
        d = dm.pair_distances(q)
        ids = np.flatnonzero(d > 0.01)  # non-penetrating pairs
        ids = ids[np.argsort(d[ids])][:6]
        dist, G = dm.pair_gradients(q, ids)
        np.testing.assert_array_equal(dist, d[ids])
        for row, k in enumerate(ids):
            fd = np.empty(7)
            for j in range(7):
                e = np.zeros(7)
                e[j] = eps
                fd[j] = (dm.pair_distances(q + e)[k] - dm.pair_distances(q - e)[k]) / (2 * eps)
            errs.append((np.linalg.norm(G[row] - fd) / max(np.linalg.norm(fd), 1e-3), dm.pairs[k]))
    return errs


def test_pair_gradients_vs_finite_differences():
    """``∇d = nᵀ(J_b(p_b) − J_a(p_a))`` against central differences.

    The formula is exact given exact witness points; with coal's default GJK
    tolerance (1e-6) the witness points and normal of curved pairs
    (cylinder–cylinder) are only good to ~1e-3 (up to a few % seen), although
    the distances themselves are accurate. So the formula is checked with a
    tight GJK tolerance at 1e-4 relative, and the default at a loose bound."""
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    scene = load_scene(ROOT / "config" / "scenes" / "example_min.yaml")
    dm = DistanceModel(robot, obstacle_geometries(scene))
    default = _fd_errors(dm, np.random.default_rng(5))
    assert len(default) >= 30
    assert max(e for e, _ in default) < 0.2
    # sphere obstacles (exact support function) are accurate even by default
    ball = [e for e, p in default if p.kind == "obstacle" and p.name_b == "ball"]
    assert all(e < 1e-4 for e in ball)
    for req in dm.geom_data.distanceRequests:
        req.gjk_tolerance = 1e-12
    tight = _fd_errors(dm, np.random.default_rng(5))
    bad = [(e, p.name_a, p.name_b) for e, p in tight if e > 1e-4]
    assert not bad, bad


def test_pair_offsets_shift_every_query(gen3_dm):
    """Pair offsets (kept clearance of moving obstacles) subtract from every
    query: pair_distances, batch, batch_lazy (still exactly the all-pairs
    minimum) and pair_gradients; raw=True gives the true distances."""
    dm, rng = gen3_dm, np.random.default_rng(3)
    q = np.array([0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57])
    raw = dm.pair_distances(q)
    off = np.where([p.kind == "obstacle" for p in dm.pairs], rng.uniform(0, 0.05, len(dm.pairs)),
                   0.0)
    try:
        dm.set_pair_offsets(off)
        np.testing.assert_array_equal(dm.pair_distances(q), raw - off)
        np.testing.assert_array_equal(dm.pair_distances(q, raw=True), raw)
        Q = q + 0.1 * rng.uniform(-1, 1, (25, 7))
        ref = np.array([np.min(dm.pair_distances(x)) for x in Q])
        np.testing.assert_array_equal(dm.batch(Q), ref)
        d_c = dm.pair_distances(q)
        np.testing.assert_array_equal(dm.batch_lazy(Q, q, d_c), ref)
        ids = np.argsort(d_c)[:3]
        d, _ = dm.pair_gradients(q, ids)
        np.testing.assert_allclose(d, d_c[ids], atol=1e-12)
        with pytest.raises(ValueError, match="pair offsets"):
            dm.set_pair_offsets(-off - 1.0)
    finally:
        dm.set_pair_offsets(np.zeros(len(dm.pairs)))


def test_lazy_batch_rows_on_demand_equal_batch_lazy():
    """LazyBatch: every row, once evaluated, is bit for bit batch_lazy's
    (capped) result; an unevaluated row's value is a lower bound of it;
    minimum() is the exact smallest result while evaluating fewer rows than
    there are samples; smallest() makes the k lowest of value − offset known."""
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    scene = load_scene(ROOT / "config" / "scenes" / "window.yaml")
    dm = DistanceModel(robot, obstacle_geometries(scene))
    q = np.array(scene.waypoints[2], float)
    r = 0.035
    Q = _ball(np.random.default_rng(11), q, r, 200)
    d_c = dm.pair_distances(q)
    cand = dm.candidate_pairs(d_c, r)
    Y = (Q - q) / r
    caps = np.min(d_c) + 0.004 * (1 - np.sum(Y * Y, axis=1))
    ref = dm.batch_lazy(Q, q, d_c, cand, caps)
    lazy = dm.lazy_batch(Q, q, d_c, cand, caps)
    assert np.all(lazy.value <= ref)
    np.testing.assert_array_equal(lazy.value[lazy.known], ref[lazy.known])
    assert lazy.minimum() == ref.min()
    assert 0 < lazy.evaluated < len(Q) // 2
    offset = 0.5 * caps
    lazy.smallest(offset, 20)
    lowest = np.argsort(ref - offset)[:20]
    assert lazy.known[lowest].all()
    rows = np.array([3, 7, 7, 150])
    np.testing.assert_array_equal(lazy.ensure(rows), ref[rows])
    np.testing.assert_array_equal(lazy.all(), ref)
    assert lazy.evaluated == int(np.sum(dm.lazy_batch(Q, q, d_c, cand, caps).value < caps))


def test_h_near_is_the_exact_minimum():
    """h_near (one configuration, the step check's query) equals batch_lazy
    and the brute-force minimum over the candidate pairs, bit for bit."""
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    scene = load_scene(ROOT / "config" / "scenes" / "window.yaml")
    dm = DistanceModel(robot, obstacle_geometries(scene))
    q = np.array(scene.waypoints[2], float)
    d_c = dm.pair_distances(q)
    cand = dm.candidate_pairs(d_c, 0.035)
    for x in _ball(np.random.default_rng(3), q, 0.035, 25):
        ref = float(dm.batch_lazy(x[None, :], q, d_c, cand)[0])
        assert dm.h_near(x, q, d_c, cand) == ref == float(np.min(dm.pair_distances(x)))


def test_pair_distances_read_the_latest_query(gen3_dm):
    """pair_distances keeps the result wrappers (DistanceModel._results):
    every call still returns that configuration's own distances (each pair
    against one coal query), also after the GeometryData was replaced."""
    dm, rng = gen3_dm, np.random.default_rng(3)
    Q = _configs(dm.robot, rng, 4)

    def one_by_one(q):
        pin.updateGeometryPlacements(dm.robot.model, dm._data, dm.geom_model, dm.geom_data,
                                     dm.robot.to_pin(q))
        return np.array([pin.computeDistance(dm.geom_model, dm.geom_data, k).min_distance
                         for k in range(len(dm.pairs))])

    for q in Q:
        np.testing.assert_array_equal(dm.pair_distances(q, raw=True), one_by_one(q))
    dm.geom_data = pin.GeometryData(dm.geom_model)
    for req in dm.geom_data.distanceRequests:  # as DistanceModel sets them: no GJK warm start
        req.gjk_initial_guess = coal.GJKInitialGuess.DefaultGuess
        req.enable_cached_gjk_guess = False
    for q in Q[::-1]:
        np.testing.assert_array_equal(dm.pair_distances(q, raw=True), one_by_one(q))


def test_pair_bounds_of_a_new_candidate_set_are_those_of_a_fresh_model():
    """The per-candidate-set layout of _pair_bounds (which columns each moving
    body shifts) is kept between ticks: after bounds of one candidate set,
    another set's bounds equal those a fresh model computes, bit for bit, and
    the first set's again equal its first result."""
    robot = Robot.from_file(ROOT / "urdf" / "gen3.urdf")
    scene = load_scene(ROOT / "config" / "scenes" / "window.yaml")
    geoms = obstacle_geometries(scene)
    dm = DistanceModel(robot, geoms)
    q = np.array(scene.waypoints[2], float)
    Q = _ball(np.random.default_rng(5), q, 0.035, 40)
    d_c = dm.pair_distances(q)
    every, some = np.arange(len(dm.pairs)), np.flatnonzero(d_c < np.median(d_c))
    first = dm._pair_bounds(Q, q, d_c, every)
    other = dm._pair_bounds(Q, q, d_c, some)
    fresh = DistanceModel(robot, geoms)
    np.testing.assert_array_equal(other, fresh._pair_bounds(Q, q, fresh.pair_distances(q), some))
    np.testing.assert_array_equal(dm._pair_bounds(Q, q, d_c, every), first)
    assert other.shape == (len(Q), len(some)) and 0 < len(some) < len(every)
