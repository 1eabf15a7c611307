"""The cloud code on the Gen3: the ray caster's ground truth scores the
self-filter, and the per-body distance bounds are checked against the exact
distance (never above it; the KD-tree bound's Lipschitz property)."""
from __future__ import annotations

import numpy as np
import pytest

from cbf_filter.core.obstacles.cloud.arm import ArmBodies
from cbf_filter.core.obstacles.cloud.camera import DepthCamera, arm_targets, look_at, scene_targets
from cbf_filter.core.distance.cloud_clearance import (FieldClearance, KDTreeClearance,
                                             exact_body_distances)
from cbf_filter.core.obstacles.cloud.groundtruth import measure_self_filter
from cbf_filter.core.obstacles.cloud.pipeline import CloudPipeline
from cbf_filter.core.obstacles.cloud.preprocess import CloudConfig
from cbf_filter.core.obstacles.cloud.selffilter import SelfFilter
from cbf_filter.core.paths import default_urdf, scene_path
from cbf_filter.core.robot.model import Robot
from cbf_filter.core.obstacles.scene import load_scene


@pytest.fixture(scope="module")
def arm():
    return ArmBodies(Robot.from_file(default_urdf()))


@pytest.fixture(scope="module")
def window():
    return load_scene(scene_path("window"))


def _camera(eye, **kw):
    R, t = look_at(eye, [0.35, 0.0, 0.35])
    return DepthCamera(320, 240, 70.0, R, t, **kw)


@pytest.mark.parametrize("wp", [0, 2])
@pytest.mark.parametrize("eye", [[0.4, -1.4, 0.8], [-0.9, 0.9, 1.2]])
def test_self_filter_on_the_ray_casters_ground_truth(arm, window, wp, eye):
    q = np.asarray(window.waypoints[wp])
    cam = _camera(eye, noise_std=0.002, dropout=0.02)
    frame = cam.render(arm_targets(arm, q) + scene_targets(window), np.random.default_rng(wp))
    sf = SelfFilter(arm, padding=0.05)
    pipe = CloudPipeline(CloudConfig(), cam.R, cam.t, sf)
    st = measure_self_filter(frame, len(arm), pipe, q)
    assert st.arm_points > 1000 and st.obstacle_points > 1000
    assert st.arm_removed >= 0.99
    assert st.obstacle_far_removed == 0


def test_no_self_filter_keeps_the_arm(arm, window):
    q = np.asarray(window.waypoints[0])
    cam = _camera([0.4, -1.4, 0.8])
    frame = cam.render(arm_targets(arm, q))
    st = measure_self_filter(frame, len(arm), CloudPipeline(CloudConfig(), cam.R, cam.t), q)
    assert st.arm_points > 1000 and st.arm_removed < 0.2


def test_occlusion_nearest_hit_wins(arm):
    from cbf_filter.core.obstacles.cloud.camera import Target
    from cbf_filter.core.obstacles.cloud.shapes import Shape

    cam = DepthCamera(16, 12, 60.0)  # at the origin looking along +z
    near = Target("near", Shape("sphere", np.array([0.1])), np.eye(3), np.array([0, 0, 1.0]))
    far = Target("far", Shape("box", np.array([2.0, 2.0, 0.1])), np.eye(3), np.array([0, 0, 2.0]))
    fr = cam.render([far, near])
    centre = fr.label[6, 8]
    assert centre == 1 and fr.xyz[6, 8, 2] == pytest.approx(0.9, abs=0.02)
    assert fr.label[0, 0] == 0 and fr.xyz[0, 0, 2] == pytest.approx(1.9, abs=1e-9)


@pytest.fixture(scope="module")
def cloud(arm, window):
    q = np.asarray(window.waypoints[2])
    cam = _camera([0.4, -1.4, 0.8], noise_std=0.002)
    frame = cam.render(arm_targets(arm, q) + scene_targets(window))
    pts = frame.xyz.reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    return CloudPipeline(CloudConfig(), cam.R, cam.t, SelfFilter(arm)).run(pts, q).cloud


@pytest.mark.parametrize("cls", [KDTreeClearance, FieldClearance])
def test_distance_bounds_never_exceed_the_true_distance(arm, window, cloud, cls):
    c = cls(arm)
    c.set_cloud(cloud)
    rng = np.random.default_rng(8)
    q0 = np.asarray(window.waypoints[2])
    Q = q0 + rng.normal(0.0, 0.15, (40, 7))
    B = c.batch(Q)
    for q, row in zip(Q, B):
        # a lower bound of the distance (not of a penetration depth: a body
        # in the cloud gets a bound <= -h, which is all a barrier needs)
        exact = np.maximum(exact_body_distances(arm, q, cloud.centres), 0.0) \
            - cloud.half_diagonal
        assert np.all(row <= exact + 1e-9)
        assert np.allclose(row, c.body_distances(q), atol=1e-6)
        # and useful where it matters: near bodies within the cover's end
        # overhang (3.4 cm at a 4 cm spacing, docs/perception.md) of the
        # exact value, the field within that plus a cell's half-diagonal
        near = (exact > -cloud.half_diagonal + 1e-9) & (exact < 0.2)  # separated, near
        slack = 0.035 + (0.02 if cls is FieldClearance else 0.0)
        assert np.all(exact[near] - row[near] < slack)


def test_kdtree_bound_is_lipschitz_in_the_joints(arm, window, cloud):
    c = KDTreeClearance(arm)
    c.set_cloud(cloud)
    q0 = np.asarray(window.waypoints[2])
    Q = q0 + np.random.default_rng(9).normal(0.0, 0.05, (200, 7))
    d0, D = c.body_distances(q0), c.batch(Q)
    assert np.all(np.abs(D - d0) <= c.motion_bound(Q - q0) + 1e-9)
    assert np.all(c.motion_bound(Q - q0) <= c.lipschitz * np.linalg.norm(Q - q0, axis=1)[:, None]
                  + 1e-12)


def test_empty_cloud_gives_no_constraint(arm, cloud):
    for cls in (KDTreeClearance, FieldClearance):
        c = cls(arm)
        c.set_cloud(cloud.subset(np.zeros(len(cloud.keys), dtype=bool)))
        assert np.all(np.isinf(c.body_distances(np.zeros(7))))


@pytest.mark.parametrize("cls", [KDTreeClearance, FieldClearance])
def test_pruned_batch_equals_the_batch_where_it_matters(arm, window, cloud, cls):
    c = cls(arm)
    c.set_cloud(cloud)
    q0 = np.asarray(window.waypoints[2])
    Q = q0 + np.random.default_rng(10).normal(0.0, 0.05, (100, 7))
    full = c.batch(Q)
    cap = np.full(100, 0.05)
    pruned = c.batch_pruned(Q, q0, c.body_distances(q0), cap)
    below = full < cap[:, None]
    assert below.any() and not below.all()
    assert np.allclose(pruned[below], full[below])
    # every entry is a lower bound of the distance: where pruned, at least cap
    # (the KD-tree bound is 1-Lipschitz, so even below the batch's value)
    skipped = ~np.isclose(pruned, full)
    assert np.all(pruned[skipped] >= cap[np.nonzero(skipped)[0]])
    if cls is KDTreeClearance:
        assert np.all(pruned <= full + 1e-9)


def test_hull_bodies_of_a_mesh_robot():
    """The Panda's links are convex hulls: the camera sees the hulls, the
    self-filter removes their points, the obstacle points it removes are
    within padding (exact distance), and the bounds stay below the exact
    distance (GJK) of the hulls."""
    from arms import PANDA_JOINTS, panda_urdf

    robot = Robot.from_file(panda_urdf(), joints=PANDA_JOINTS)
    arm = ArmBodies(robot)
    assert sum(s.kind == "convex" for s in arm.shapes) >= 7
    scene = load_scene(scene_path("panda_block"))
    q = np.asarray(scene.start)
    cam = _camera([0.4, -1.4, 0.8], noise_std=0.002)
    frame = cam.render(arm_targets(arm, q) + scene_targets(scene))
    sf = SelfFilter(arm, padding=0.05)
    st = measure_self_filter(frame, len(arm), CloudPipeline(CloudConfig(), cam.R, cam.t, sf), q)
    assert st.arm_points > 1000 and st.obstacle_points > 100
    assert st.arm_removed >= 0.99 and st.obstacle_far_removed == 0
    pts = frame.xyz.reshape(-1, 3)
    cloud = CloudPipeline(CloudConfig(), cam.R, cam.t, sf).run(
        pts[np.isfinite(pts).all(axis=1)], q).cloud
    c = KDTreeClearance(arm)
    c.set_cloud(cloud)
    for qq in q + np.random.default_rng(11).normal(0.0, 0.2, (5, 7)):
        exact = np.maximum(exact_body_distances(arm, qq, cloud.centres), 0) - cloud.half_diagonal
        assert np.all(c.body_distances(qq) <= exact + 1e-9)


def test_cloud_bench_command_prints_its_figures(tmp_path, capsys):
    import json

    from cbf_filter.tools.cli import main

    out = tmp_path / "cb.json"
    assert main(["cloud-bench", "--width", "96", "--height", "72", "--repeats", "2",
                 "--samples", "16", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    for line in ("preprocessing per cloud", "self-filter against the ray caster's ground truth",
                 "kdtree", "field", "coal OcTree", "reference: the scene as primitives"):
        assert line in text
    res = json.loads(out.read_text())
    assert {r["view"] for r in res["self_filter"]} == {"side", "back"}
    assert all(r["obstacle_far_removed"] == 0 for r in res["self_filter"])
    assert res["distance"]["kdtree"]["never_above_exact"]


def test_exact_distances_remove_the_cover_overhang(arm, window, cloud):
    c = KDTreeClearance(arm)
    c.set_cloud(cloud)
    q0 = np.asarray(window.waypoints[2])
    cap, seen = 0.1, 0
    for q in q0 + np.random.default_rng(12).normal(0.0, 0.1, (10, 7)):
        ex = c.exact_distances(q, cap)
        truth = exact_body_distances(arm, q, cloud.centres) - cloud.half_diagonal
        cover = c.body_distances(q)
        near = truth < cap - cloud.half_diagonal
        assert np.allclose(ex[near], truth[near])
        assert np.all(ex <= np.maximum(truth, -cloud.half_diagonal) + 1e-9)
        assert np.all(ex[near] >= cover[near] - 1e-9)
        seen += int(near.sum())
    assert seen >= 10


def test_offload_bench_runs_the_three_settings(arm, window):
    from cbf_filter.tools.cloud_offload import offload_bench

    q = np.asarray(window.waypoints[0])
    cam = _camera([0.4, -1.4, 0.8])
    frame = cam.render(arm_targets(arm, q) + scene_targets(window))
    res = offload_bench(arm, window, frame, cam, q, 0.5)
    assert set(res) == {"alone", "thread", "process"}
    assert all(r["ticks"] > 10 for r in res.values())
    assert res["thread"]["clouds_per_s"] > 0 and res["process"]["clouds_per_s"] > 0


def test_a_static_base_cast_once_gives_the_same_frame(arm, window):
    q = np.asarray(window.waypoints[2])
    cam = _camera([0.4, -1.4, 0.8])
    full = cam.render(arm_targets(arm, q) + scene_targets(window))
    d, l = cam.cast(scene_targets(window), offset=len(arm))
    layered = cam.finish(*cam.cast(arm_targets(arm, q), d.copy(), l.copy()))
    assert np.array_equal(full.label, layered.label)
    assert np.allclose(full.xyz, layered.xyz, equal_nan=True)
