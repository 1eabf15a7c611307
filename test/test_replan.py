"""Route shift (replan.py) and the follower's use of it."""

import numpy as np
import pinocchio as pin
import pytest

from cbf_filter.tools.bench import SCENE_FILTER_DEFAULTS
from cbf_filter.tools.bench.runner import (FollowerConfig, TrialOptions, WaypointFollower,
                                           load_robot_for, run_trial, scene_joint_order,
                                           trial_world)
from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.paths import scene_path
from cbf_filter.planner.replan import ReplanConfig, RouteShifter, shift_directions
from cbf_filter.core.filter.safety_filter import FilterConfig, obstacle_geometries
from cbf_filter.core.obstacles.scene import load_scene


@pytest.fixture(scope="module")
def shelf():
    scene = load_scene(scene_path("shelf_left"))
    robot = load_robot_for(scene)
    return scene, robot


def test_shift_directions_are_the_26_unit_grid_directions():
    d = shift_directions()
    assert d.shape == (26, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert len({tuple(np.round(v, 6)) for v in d}) == 26


def test_ik_moves_the_last_joint_by_the_shift_and_keeps_its_orientation(shelf):
    scene, robot = shelf
    sh = RouteShifter(robot, DistanceModel(robot))
    w = scene_joint_order(robot, scene, scene.waypoints[-1])
    delta = np.array([0.002, -0.003, 0.004])
    new = sh.shifted([w], delta)
    assert new is not None
    M0, M1 = sh.placement(w), sh.placement(new[0])
    assert np.linalg.norm(M1.translation - M0.translation - delta) < 2e-5
    assert np.linalg.norm(pin.log3(M1.rotation @ M0.rotation.T)) < 2e-4


def test_straightened_points_lie_on_the_workspace_line(shelf):
    scene, robot = shelf
    sh = RouteShifter(robot, DistanceModel(robot))
    a, b = (scene_joint_order(robot, scene, w) for w in scene.waypoints[-2:])
    route, through = sh.straightened([a, b])
    assert through[0] is False and through[-1] is False and all(through[1:-1])
    pa, pb = sh.placement(a).translation, sh.placement(b).translation
    assert len(route) - 1 >= np.linalg.norm(pb - pa) / sh.cfg.cartesian_step
    for q in route[1:-1]:
        p = sh.placement(q).translation
        s = (p - pa) @ (pb - pa) / np.sum((pb - pa) ** 2)
        assert np.linalg.norm(p - (pa + s * (pb - pa))) < 5e-5  # IK residual 1e-5 + rounding


def test_best_shift_clears_a_route_the_perturbation_blocked(shelf):
    """Trial 9 lifts the shelf 4.3 mm against a 1.4 mm slot: the planned
    insertion runs into the block; the best shifted, straightened route clears."""
    scene, robot = shelf
    _, world = trial_world(robot, scene, 9)
    sh = RouteShifter(robot, DistanceModel(robot, obstacle_geometries(world, 0.0)))
    route = [scene_joint_order(robot, scene, w) for w in scene.waypoints[-2:]]
    assert sh.clearance(route) < -1e-3
    found = sh.best(route, route[-1], scene.goal_tolerance)
    assert found is not None
    new, through, score, delta = found
    assert score > 5e-4 and sh.clearance(new) == pytest.approx(score)
    assert delta[2] > 0.002  # it went up, with the shelf
    assert np.linalg.norm(new[-1] - route[-1]) <= 0.5 * scene.goal_tolerance


class _StuckShifter:
    def __init__(self):
        self.calls = 0

    def best(self, route, goal, tol):
        self.calls += 1
        return None


def test_follower_replans_only_when_the_arm_does_not_follow():
    wps = [np.array([1.0, 0.0]), np.array([2.0, 0.0])]
    cfg = FollowerConfig(replan=ReplanConfig(enabled=True, window=0.5))
    free = _StuckShifter()
    f = WaypointFollower(wps, np.array([1.0, 1.0]), np.array([False, False]), 0.01, cfg, free)
    q = np.zeros(2)
    for k in range(300):  # the arm does what it is told
        q = q + f.command(q, 0.01 * k) * 0.01
    assert free.calls == 0
    held = _StuckShifter()
    f = WaypointFollower(wps, np.array([1.0, 1.0]), np.array([False, False]), 0.01, cfg, held)
    q = np.zeros(2)
    for k in range(70):  # held back by a filter: no motion at all
        f.command(q, 0.01 * k)
    assert held.calls == 1  # once the window is full, then not before the next window
    for k in range(70, 400):
        f.command(q, 0.01 * k)
    assert held.calls == cfg.replan.max_replans


def test_replanning_follower_gets_through_a_trial_the_plain_one_cannot(shelf):
    scene, robot = shelf
    cfg = FilterConfig(**SCENE_FILTER_DEFAULTS["shelf_left"])
    res, _ = run_trial(robot, scene, cfg, 9, FollowerConfig(replan=ReplanConfig(enabled=True)),
                       TrialOptions(keep_trace=False))
    assert res.success and not res.collided and res.replans >= 1
