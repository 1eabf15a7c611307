"""The depth cloud inside the sampled SDF (SafetyFilter.set_cloud): the cloud
lowers h near a body, samples between cloud points are never credited with
more clearance than the measured points allow, removing the cloud restores
the primitive-only ticks bit for bit, the margin grows with the cloud's age,
gradients match the exact distance, and a replay is bit for bit."""
from __future__ import annotations

import numpy as np
import pytest

from cbf_filter.core.distance.cloud_clearance import KDTreeClearance
from cbf_filter.core.distance.cloud_monitor import CloudSnapshot
from cbf_filter.core.distance.cloud_pairs import CloudPairs, arm_bodies_for
from cbf_filter.core.obstacles.cloud.preprocess import CloudConfig, VoxelGrid, voxelize
from cbf_filter.core.obstacles.cloud.shapes import exact_min_distance
from cbf_filter.core.paths import default_urdf, scene_path
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.filter.safety_filter import FilterConfig, SafetyFilter
from cbf_filter.core.obstacles.scene import load_scene


@pytest.fixture(scope="module")
def setup():
    robot = Robot.from_file(default_urdf())
    scene = load_scene(scene_path("window"))
    q0, q1 = (np.asarray(w, dtype=float) for w in scene.waypoints[:2])
    return robot, arm_bodies_for(robot), scene, q0, q1


def _snapshot(bodies, P, stamp=0.0, q=None):
    cloud = voxelize(np.asarray(P, dtype=float), VoxelGrid.of(CloudConfig()), 1)
    kd = KDTreeClearance(bodies)
    kd.set_cloud(cloud)
    return CloudSnapshot(kd, stamp, q, len(cloud.keys), 0, {})


def _wall_near_wrist(bodies, q, gap=0.08, spacing=0.02):
    """A square of points ``gap`` in +x of the last body's origin."""
    R, t = bodies.placements(q)
    c = t[bodies.moving[-1]]
    g = np.arange(-0.15, 0.15 + 1e-9, spacing)
    return np.array([[c[0] + gap, c[1] + y, c[2] + z] for y in g for z in g])


def _true_h(bodies, q, P):
    """Exact smallest distance of the moving bodies to the points ``P``."""
    R, t = bodies.placements(q)
    return min(exact_min_distance(bodies.shapes[b], (P - t[b]) @ R[b]) for b in bodies.moving)


def _nominal(q0, q1, speed=0.5):
    u = q1 - q0
    return u / np.abs(u).max() * speed


def test_the_cloud_lowers_h_where_a_point_is_near_a_body(setup):
    robot, bodies, _, q0, q1 = setup
    f = SafetyFilter(robot, None, FilterConfig())
    before = f.step(q0, _nominal(q0, q1), 0.0)
    P = _wall_near_wrist(bodies, q0, gap=0.05)
    f.set_cloud(_snapshot(bodies, P))
    after = f.step(q0, _nominal(q0, q1), 0.0)
    truth = _true_h(bodies, q0, P)
    assert truth < before.h  # the wall is nearer than anything the arm had
    # h is the exact distance to the voxel centres less half a diagonal: a
    # lower bound of the distance to the points, within a voxel of it
    assert truth - 0.02 < after.h <= truth + 1e-9
    assert after.closest.label.endswith("-cloud")
    assert after.closest.pair.kind == "cloud"
    assert np.linalg.norm(after.closest.point_b - after.closest.point_a) == pytest.approx(
        after.h + 0.01 * np.sqrt(3), abs=1e-6)


def test_samples_between_cloud_points_are_never_falsely_safe(setup):
    """Sparse points (6 cm apart, wider than the cover spheres' spacing): at
    every sample of the ball the lazy batch's value, evaluated or bound, is at
    most the exact distance to the measured points."""
    robot, bodies, _, q0, q1 = setup
    P = _wall_near_wrist(bodies, q0, gap=0.06, spacing=0.06)
    f = SafetyFilter(robot, None, FilterConfig(method="sampled_cbf"))
    f.set_cloud(_snapshot(bodies, P))
    dm = f.distance
    d_c = dm.pair_distances(q0)
    rng = np.random.default_rng(1)
    Y = rng.standard_normal((200, robot.n))
    Y *= (rng.random(200) ** (1 / robot.n) / np.linalg.norm(Y, axis=1))[:, None]
    Q = q0 + 0.3 * Y
    cloud_only = np.zeros(len(dm.pairs), dtype=bool)
    cloud_only[dm._n_prim:] = True
    lazy = dm.lazy_batch(Q, q0, d_c, cloud_only, np.full(len(Q), np.inf))
    bounds = lazy.value.copy()
    values = lazy.all()
    exact = np.array([_true_h(bodies, q, P) for q in Q])
    assert np.all(bounds <= values + 1e-12)  # a row only rises when evaluated
    assert np.all(values <= exact + 1e-9)
    assert np.min(exact - values) < 0.02  # and it is not vacuous
    # the end-point check (h_near) and the batch reference too
    for q in Q[:20]:
        assert dm.h_near(q, q0, d_c, cloud_only) <= _true_h(bodies, q, P) + 1e-9
    assert np.all(dm.batch(Q[:20], cloud_only) <= exact[:20] + 1e-9)
    # the lean sphere placement of the lazy rows is the clearance module's
    c = dm.cloud.clearance
    assert np.allclose(dm.cloud._cover_points(Q[:5]), c.cover_world(*bodies.placements_batch(Q[:5])))


@pytest.mark.parametrize("gap", [0.05, 0.4])
def test_h_near_with_cloud_and_primitives_is_the_exact_minimum(setup, gap):
    """The step check's query with both kinds of pair (the group with the lower
    bound goes first: the cloud near the wall, the window's primitives with
    the wall far) is the minimum over every candidate pair, bit for bit."""
    robot, bodies, scene, q0, _ = setup
    f = SafetyFilter(robot, scene, FilterConfig(method="sampled_cbf"))
    f.set_cloud(_snapshot(bodies, _wall_near_wrist(bodies, q0, gap=gap)))
    dm = f.distance
    d_c = dm.pair_distances(q0)
    cand = np.ones(len(dm.pairs), dtype=bool)
    rng = np.random.default_rng(7)
    cloud_decides = 0
    for x in q0 + 0.05 * rng.standard_normal((25, robot.n)):
        d = dm.pair_distances(x)
        assert dm.h_near(x, q0, d_c, cand) == float(np.min(d))
        cloud_decides += int(np.argmin(d)) >= dm._n_prim
    assert cloud_decides == (25 if gap < 0.1 else 0)  # both orders taken


def _run(f, q0, q1, ticks=6):
    out, q = [], q0.copy()
    for k in range(ticks):
        r = f.step(q, _nominal(q0, q1), 0.01 * k)
        out.append(r)
        q = q + r.u * 0.01
    return out


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert np.array_equal(x.u, y.u) and x.path == y.path and x.reason == y.reason
        assert np.array_equal([x.h, x.end_h, x.min_sample_h], [y.h, y.end_h, y.min_sample_h],
                              equal_nan=True)


@pytest.mark.parametrize("method", ["sampled_cbf", "linearized_sdf"])
def test_set_cloud_none_restores_the_primitive_ticks_bit_for_bit(setup, method):
    robot, bodies, scene, q0, q1 = setup
    cfg = FilterConfig(method=method)
    ref = _run(SafetyFilter(robot, scene, cfg), q0, q1)
    f = SafetyFilter(robot, scene, cfg)
    f.set_cloud(_snapshot(bodies, _wall_near_wrist(bodies, q0, gap=0.05)))
    with_cloud = _run(f, q0, q1)
    assert any(not np.array_equal(a.u, b.u) for a, b in zip(ref, with_cloud))
    f.set_cloud(None)
    f.record_command(np.zeros(robot.n))
    _same(ref, _run(f, q0, q1))
    assert len(f.distance.pairs) == f.distance._n_prim


def test_replay_with_the_same_snapshot_is_bit_for_bit(setup):
    robot, bodies, scene, q0, q1 = setup
    snap = _snapshot(bodies, _wall_near_wrist(bodies, q0, gap=0.05))
    runs = []
    for _ in range(2):
        f = SafetyFilter(robot, scene, FilterConfig())
        f.set_cloud(snap, max_obstacle_speed=0.2)
        runs.append(_run(f, q0, q1))
    _same(*runs)


def test_the_margin_grows_with_the_clouds_age(setup):
    robot, bodies, _, q0, q1 = setup
    f = SafetyFilter(robot, None, FilterConfig())
    f.set_cloud(_snapshot(bodies, _wall_near_wrist(bodies, q0), stamp=1.0), max_obstacle_speed=0.5)
    T = f.horizon + f.config.moving_clearance_time
    kept = []
    for t in (1.0, 1.1, 1.3):
        f.step(q0, np.zeros(robot.n), t)
        kept.append(f.distance.cloud_margin)
    assert kept == pytest.approx([0.5 * T, 0.5 * (0.1 + T), 0.5 * (0.3 + T)])
    assert f.cloud_margin(1.3) == pytest.approx(kept[-1])
    # the sampled clearance of the same state falls by the same amount
    d = [f.distance.pair_distances(q0)[f.distance._n_prim:] for _ in range(1)]
    f.distance.set_cloud_margin(0.0)
    assert np.allclose(f.distance.pair_distances(q0)[f.distance._n_prim:] - d[0], kept[-1])


def test_the_self_filters_reach_is_kept_on_top(setup):
    """A snapshot from the monitor says how close to the arm its self-filter
    removed points; the filter keeps that much more from the cloud."""
    from cbf_filter.core.obstacles.cloud.selffilter import SelfFilter

    robot, bodies, _, q0, _ = setup
    assert SelfFilter(bodies, padding=0.04).reach == pytest.approx(0.04)
    assert SelfFilter(bodies, padding=0.04, scale=1.1).reach > 0.04
    base = _snapshot(bodies, _wall_near_wrist(bodies, q0))
    guarded = CloudSnapshot(base.clearance, 0.0, q0, base.voxels, 0, {}, hidden_within=0.04)
    f = SafetyFilter(robot, None, FilterConfig())
    P = f.distance._n_prim
    f.set_cloud(base)
    f.step(q0, np.zeros(robot.n), 0.0)
    d0 = f.distance.pair_distances(q0)[P:]
    f.set_cloud(guarded)
    f.step(q0, np.zeros(robot.n), 0.0)
    assert f.distance.cloud_margin == pytest.approx(0.04)
    assert np.allclose(f.distance.pair_distances(q0)[P:], d0 - 0.04)


def test_cloud_gradients_match_finite_differences_of_the_distance(setup):
    """The gradient of the cloud pair's value (the distance to the cluster's
    hull, a small blob here: one nearest point, so the distance is smooth)."""
    robot, bodies, _, q0, _ = setup
    R, t = bodies.placements(q0)
    P = t[bodies.moving[-1]] + np.array([[0.07, 0.013, -0.021], [0.075, 0.02, -0.01],
                                         [0.08, 0.01, -0.03], [0.09, 0.025, -0.02]])
    f = SafetyFilter(robot, None, FilterConfig())
    f.set_cloud(_snapshot(bodies, P))
    dm = f.distance
    k = dm._n_prim + len(dm.cloud) - 1  # the last body, facing the wall
    d, G = dm.pair_gradients(q0, [k])
    eps = 1e-6
    fd = np.array([(dm.cloud.witness(q0 + eps * e, k - dm._n_prim)[0]
                    - dm.cloud.witness(q0 - eps * e, k - dm._n_prim)[0]) / (2 * eps)
                   for e in np.eye(robot.n)])
    assert d[0] == pytest.approx(dm.pair_distances(q0)[k], abs=1e-6)
    assert np.allclose(G[0], fd, atol=1e-4)


def test_a_cloud_of_another_robot_or_a_bad_speed_is_refused(setup):
    robot, bodies, _, q0, _ = setup
    f = SafetyFilter(robot, None, FilterConfig())
    snap = _snapshot(bodies, _wall_near_wrist(bodies, q0))
    with pytest.raises(ValueError, match="max_obstacle_speed"):
        f.set_cloud(snap, -1.0)
    other = Robot.from_file(default_urdf())
    other.bodies = other.bodies[:-1]
    with pytest.raises(ValueError, match="arm_bodies_for"):
        CloudPairs(other, snap.clearance)


@pytest.mark.parametrize("method", ["sampled_cbf", "linearized_sdf"])
def test_a_tick_out_of_time_is_clear_of_the_cloud_too(setup, method):
    """The deadline command (Lipschitz-scaled nominal, or the certified
    linearised step) counts the cloud's pairs: pushed at a wall it stops short."""
    import math

    robot, bodies, _, q0, _ = setup
    P = _wall_near_wrist(bodies, q0, gap=0.05)
    f = SafetyFilter(robot, None, FilterConfig(method=method))
    f.set_cloud(_snapshot(bodies, P))
    R, t = bodies.placements(q0)
    # a nominal that drives the wrist at the wall: the Jacobian direction of +x
    eps = 1e-4
    J = np.array([(bodies.placements(q0 + eps * e)[1][bodies.moving[-1]] - t[bodies.moving[-1]])
                  / eps for e in np.eye(robot.n)]).T
    u = np.linalg.pinv(J) @ np.array([1.0, 0.0, 0.0])
    u *= 1.0 / np.abs(u).max()
    res = f.step(q0, u, 0.0, deadline=-math.inf)
    assert res.path == "deadline"
    blind = SafetyFilter(robot, None, FilterConfig(method=method)).step(q0, u, 0.0,
                                                                      deadline=-math.inf)
    assert np.linalg.norm(res.u) < np.linalg.norm(blind.u)  # the cloud cut it
    dm = f.distance
    for s in np.linspace(0.0, 1.0, 11):
        q = q0 + s * res.u * res.horizon
        assert _true_h(bodies, q, P) > 0.0
        assert dm.pair_distances(q)[dm._n_prim:].min() >= min(
            0.0, dm.pair_distances(q0)[dm._n_prim:].min()) - 1e-9
