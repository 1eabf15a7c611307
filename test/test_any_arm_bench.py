"""Public arms (example-robot-data's Panda and UR5, as shipped) through the
core: hulls vs meshes, the exact-where-it-matters true clearance, and one
closed-loop trial of each robot's scene with the filter and without."""

import numpy as np
import pytest

from cbf_filter.tools.bench.runner import TrialOptions, TrueClearance, load_robot_for, run_trial
from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.paths import scene_path
from cbf_filter.core.filter.safety_filter import FilterConfig, obstacle_geometries
from cbf_filter.core.obstacles.scene import load_scene

SCENES = ("panda_block", "ur5_block")


@pytest.fixture(scope="module", params=SCENES)
def world(request):
    scene = load_scene(scene_path(request.param))
    hull = load_robot_for(scene)
    mesh = load_robot_for(scene, collision_geometry="mesh")
    mesh.self_pairs = list(hull.self_pairs)
    return scene, hull, mesh


def test_scene_names_a_public_robot_loaded_as_shipped(world):
    scene, hull, mesh = world
    assert scene.robot.startswith("package://example-robot-data/")
    assert hull.name in scene.name and hull.joint_names == scene.joints
    assert hull.srdf_source and "/srdf/" in hull.srdf_source  # found in ../srdf/
    assert hull.collision_geometry == "hull" and mesh.collision_geometry == "mesh"
    assert any("convex hulls" in n for n in hull.notes)


def test_hulls_never_overestimate_the_clearance(world):
    """A hull contains its mesh: every pair's hull distance is at most the
    mesh distance (the safe direction), at random configurations."""
    scene, hull, mesh = world
    obs = obstacle_geometries(scene)
    dh, dm = DistanceModel(hull, obs), DistanceModel(mesh, obs)
    rng = np.random.default_rng(3)
    start = np.asarray(scene.start)
    for _ in range(20):
        q = np.clip(start + rng.uniform(-0.5, 0.5, hull.n), hull.lower, hull.upper)
        a, b = dh.pair_distances(q), dm.pair_distances(q)
        assert np.all(a <= b + 1e-6), np.max(a - b)


def test_true_clearance_is_exact_below_its_threshold(world):
    scene, hull, mesh = world
    obs = obstacle_geometries(scene)
    exact = DistanceModel(mesh, obs)
    truth = TrueClearance(DistanceModel(hull, obs), DistanceModel(mesh, obs), exact_below=0.01)
    goal = np.asarray(scene.waypoints[-1])
    start = np.asarray(scene.start)
    close = 0
    for s in np.linspace(0.0, 1.0, 41):
        q = start + (goal - start) * s
        t, e = truth(q), float(exact.pair_distances(q).min())
        if e < 0.01:
            close += 1
            assert t == pytest.approx(e, abs=1e-9)
        else:
            assert 0.01 <= t <= e + 1e-9  # a lower bound, never below the threshold
    assert close > 0  # the straight path does come close (it cuts the block)


@pytest.mark.parametrize("method, collides", [("passthrough", True), ("sampled_cbf", False)])
def test_scene_trial(world, method, collides):
    """Without the filter the straight path collides; with it the arm gets to
    the goal without touching the block or itself (seed 0)."""
    scene, hull, mesh = world
    r, _ = run_trial(hull, scene, FilterConfig(method=method), 0,
                     options=TrialOptions(keep_trace=False), truth_robot=mesh)
    assert r.collided is collides
    if not collides:
        assert r.success and r.min_clearance_m > 0.0
