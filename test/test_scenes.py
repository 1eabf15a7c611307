"""The benchmark scenes test something: start and goal are collision-free,
the nominal follower alone (passthrough) collides, and the paper's method
gets through. The closed-loop checks run one unperturbed trial per scene;
sampled_cbf uses N = 138 (risk 0.5) instead of the default 368 to keep the
run time modest."""

import numpy as np
import pytest

from cbf_filter.tools.bench import SCENE_FILTER_DEFAULTS
from cbf_filter.tools.bench.runner import TrialOptions, load_robot_for, run_trial, scene_joint_order
from cbf_filter.core.distance.model import DistanceModel
from cbf_filter.core.paths import scene_path
from cbf_filter.core.filter.safety_filter import FilterConfig, obstacle_geometries
from cbf_filter.core.obstacles.scene import load_scene

SCENES = ["window", "window_moving", "shelf_left", "shelf_right"]
MARGIN = {k: v["margin"] for k, v in SCENE_FILTER_DEFAULTS.items() if "margin" in v}


def _load(name):
    scene = load_scene(scene_path(name))
    return scene, load_robot_for(scene)


@pytest.mark.parametrize("name", SCENES)
def test_start_and_goal_are_collision_free(name):
    scene, robot = _load(name)
    assert scene.start is not None and len(scene.waypoints) >= 2
    assert scene.goal_tolerance > 0 and scene.time_limit > 0
    dm = DistanceModel(robot, obstacle_geometries(scene, 0.0))
    start = scene_joint_order(robot, scene, scene.start)
    goal = scene_joint_order(robot, scene, scene.waypoints[-1])
    times = np.linspace(0.0, 10.0, 41) if scene.has_moving() else [0.0]
    for t in times:
        dm.update_placements([o.pose_at(t).to_se3() for o in scene.obstacles])
        assert dm.h(start) > 0.0, f"start collides at t={t}"
        assert dm.h(goal) > 0.0, f"goal collides at t={t}"
    # the goal keeps more than the filter's margin (it can be reached)
    dm.update_placements([o.pose_at(0.0).to_se3() for o in scene.obstacles])
    assert dm.h(goal) > MARGIN.get(name, 0.003)


#: Seconds of the passthrough trial the collision check needs: the nominal
#: enters the window's board within its first second (at 0.8-0.9 s); the rest
#: of the run, through the board to the goal, adds nothing to check (and costs
#: 20 s of ground truth on window_moving). The shelves: their whole time limit.
PASSTHROUGH_TIME = {"window": 3.0, "window_moving": 3.0}


@pytest.mark.parametrize("name", SCENES)
def test_passthrough_collides(name):
    scene, robot = _load(name)
    res, _ = run_trial(robot, scene, FilterConfig(method="passthrough"), 0,
                       options=TrialOptions(0.0, 0.0, keep_trace=False,
                                            time_limit=PASSTHROUGH_TIME.get(name)))
    assert res.min_clearance_m < 0.0 and res.collided and not res.success


@pytest.mark.parametrize("name", SCENES)
def test_sampled_cbf_reaches_goal_without_collision(name):
    scene, robot = _load(name)
    cfg = FilterConfig(method="sampled_cbf", samples=138, margin=MARGIN.get(name, 0.003))
    res, _ = run_trial(robot, scene, cfg, 0, options=TrialOptions(0.0, 0.0, keep_trace=False))
    assert not res.collided, f"min clearance {res.min_clearance_m * 1e3:.2f} mm"
    assert res.success, f"goal not reached in {scene.time_limit} s"
