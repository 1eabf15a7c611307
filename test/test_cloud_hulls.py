"""The clusters' hulls the filter checks the cloud with (core/distance/cloud_hulls.py):
every voxel centre lies in its cluster's hull, the hull distance less half a
voxel diagonal never exceeds the exact distance to the measured points, the
per-sample directional bounds never exceed the hull distances, and the rows'
early stop is exact below its limit and a lower bound above it."""
from __future__ import annotations

import coal
import numpy as np
import pytest

from cbf_filter.core.distance.cloud_clearance import KDTreeClearance, exact_body_distances
from cbf_filter.core.distance.cloud_hulls import HullBounds, cluster_hulls, cluster_labels
from cbf_filter.core.distance.cloud_pairs import arm_bodies_for
from cbf_filter.core.obstacles.cloud.preprocess import CloudConfig, VoxelGrid, voxelize
from cbf_filter.core.paths import default_urdf, scene_path
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.obstacles.scene import load_scene


@pytest.fixture(scope="module")
def arm():
    robot = Robot.from_file(default_urdf())
    scene = load_scene(scene_path("window"))
    return robot, arm_bodies_for(robot), np.asarray(scene.waypoints[1], dtype=float)


def _cloud(bodies, q, rng):
    """Points near the arm at ``q``: a solid blob, a flat wall (no 3-D hull of
    its centres), a line and scattered single points."""
    R, t = bodies.placements(q)
    c = t[bodies.moving[-1]]
    blob = c + np.array([0.12, 0.0, 0.0]) + rng.uniform(-0.04, 0.04, (400, 3))
    g = np.arange(-0.1, 0.1, 0.01)
    wall = np.array([[c[0] - 0.1, c[1] + y, c[2] + z] for y in g for z in g])
    line = c + np.array([0.0, 0.15, 0.0]) + np.outer(np.linspace(-0.1, 0.1, 20), [0, 0, 1.0])
    scatter = c + rng.uniform(-0.3, 0.3, (12, 3))
    return np.vstack([blob, wall, line, scatter])


def _points_inside(hull, P):
    req, ident, probe = coal.DistanceRequest(), coal.Transform3s(), coal.Sphere(1e-9)
    out = []
    for p in P:
        res = coal.DistanceResult()
        coal.distance(hull, ident, probe, coal.Transform3s(np.eye(3), p), req, res)
        out.append(res.min_distance)
    return np.array(out)


@pytest.mark.parametrize("max_clusters", [16, 3])
def test_every_centre_lies_in_its_clusters_hull(arm, max_clusters):
    robot, bodies, q = arm
    cloud = voxelize(_cloud(bodies, q, np.random.default_rng(0)), VoxelGrid.of(CloudConfig()), 1)
    labels = cluster_labels(cloud, max_clusters)
    assert labels.min() == 0 and labels.max() + 1 <= max_clusters
    H = cluster_hulls(cloud, max_clusters)
    assert len(H) == labels.max() + 1 and H.cells.sum() == len(cloud.centres)
    for k, hull in enumerate(H.hulls):
        assert np.all(_points_inside(hull, cloud.centres[labels == k]) <= 1e-6)


def test_hull_values_and_sample_bounds_are_lower_bounds(arm):
    robot, bodies, q0 = arm
    rng = np.random.default_rng(3)
    P = _cloud(bodies, q0, rng)
    kd = KDTreeClearance(bodies)
    kd.set_cloud(voxelize(P, VoxelGrid.of(CloudConfig()), 1))
    ids = np.asarray(kd.ids)
    hb = HullBounds(robot, bodies.chain, ids, kd.hulls, kd.half_diagonal)
    Y = rng.standard_normal((60, robot.n))
    Q = q0 + 0.4 * Y / np.linalg.norm(Y, axis=1, keepdims=True) * rng.random((60, 1))
    js = np.arange(len(ids))
    values = hb.batch(Q, js)
    exact = np.array([exact_body_distances(bodies, q, P) for q in Q])
    # the hull distance less h is at most the distance to the measured points
    assert np.all(values <= exact + 1e-9)
    assert np.min(exact - values) < 0.03  # and not vacuous
    tick = hb.tick(Q, q0, js)
    bounds = tick.bounds()
    assert np.all(bounds <= values + 1e-9)  # the directional bound never exceeds the value
    assert np.mean(bounds > values - 0.05) > 0.3  # and is often tight
    # rows: exact below the limit, a lower bound (at least the limit) above it
    need = np.ones((len(Q), len(js)), dtype=bool)
    stop = np.full(len(Q), np.median(values.min(axis=1)))
    got = tick.rows(list(range(len(Q))), need, stop)
    true = values.min(axis=1)
    below = true < stop
    assert below.any() and (~below).any()
    assert np.allclose(got[below], true[below], atol=1e-9)
    assert np.all(got[~below] >= stop[~below] - 1e-9) and np.all(got <= true + 1e-9)
    # one configuration: the values and the witness agree with the batch
    v0 = hb.values(Q[0])
    assert np.allclose(v0, values[0])
    j = int(np.argmin(v0))
    d, pa, pb, n = hb.witness(Q[0], j)
    assert d == pytest.approx(v0[j]) and np.linalg.norm(pb - pa) == pytest.approx(
        abs(d + kd.half_diagonal), abs=1e-6)


def test_one_body_on_demand_is_pose_gaps_and_the_step_query_is_exact(arm):
    """``body_at`` (the step check's query places only the bodies it visits)
    gives :meth:`pose_gaps`' joint poses bit for bit and its gaps, and the
    query ``CloudPairs.near`` is the smallest hull value below its stop and
    at least the stop above it."""
    from cbf_filter.core.distance.cloud_pairs import CloudPairs

    robot, bodies, q0 = arm
    rng = np.random.default_rng(5)
    kd = KDTreeClearance(bodies)
    kd.set_cloud(voxelize(_cloud(bodies, q0, rng), VoxelGrid.of(CloudConfig()), 1))
    cp = CloudPairs(robot, kd)
    hb, js = cp.hull, np.arange(len(cp))
    for q in q0 + 0.2 * rng.standard_normal((10, robot.n)):
        pose = hb.body_at(q)  # before pose_gaps caches q: its own kinematics
        poses, G = hb.pose_gaps(q)
        for j in js.tolist():
            R, t, gap = pose(j)
            assert np.array_equal(R, poses[j][0]) and np.array_equal(t, poses[j][1])
            assert np.allclose(gap, G[j], atol=1e-12)
        values = hb.values(q)
        low = np.full(len(js), -np.inf)
        assert cp.near(q, js, low, np.inf) == values.min()
        stop = float(np.sort(values)[1])  # the smallest is below it, the next is not
        assert cp.near(q, js, low, stop) == values.min()
        assert cp.near(q, js, low, float(values.min()) - 1e-3) >= float(values.min()) - 1e-3
