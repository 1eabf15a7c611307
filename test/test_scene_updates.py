"""core/obstacles/scene/updates.py: marker updates (plain values) -> the obstacle set,
with max_obstacles and the refusal reasons; no ROS."""
from __future__ import annotations

import pytest

from cbf_filter.core.obstacles.scene import Obstacle, Pose, Scene, SceneError
from cbf_filter.core.obstacles.scene.updates import (MarkerUpdate, ObstacleSet, SceneUpdater,
                                           apply_updates, too_many_markers)


def ball(name: str, x: float = 0.5) -> Obstacle:
    return Obstacle(name, "sphere", Pose.from_marker([x, 0.0, 0.4], [0, 0, 0, 0]), radius=0.05)


def add(key: str, x: float = 0.5) -> MarkerUpdate:
    return MarkerUpdate("add", key, lambda: ball(key, x))


def bad(key: str, why: str = "scale.x must be positive finite, got nan") -> MarkerUpdate:
    def build() -> Obstacle:
        raise ValueError(f"obstacles marker '{key}': {why}")
    return MarkerUpdate("add", key, build)


def static_set() -> ObstacleSet:
    return ObstacleSet.of(Scene([ball("table"), ball("wall")]))


def test_add_delete_and_clear_keep_the_static_obstacles():
    ms, refused = apply_updates([add("a/1"), add("a/2"), add("b/1")], static_set(), 10)
    assert refused == [] and ms.live == {"a/1", "a/2", "b/1"}
    assert list(ms.obstacles) == ["table", "wall", "a/1", "a/2", "b/1"]
    ms, _ = apply_updates([MarkerUpdate("delete", "a/1"), MarkerUpdate("delete", "table")], ms, 10)
    assert list(ms.obstacles) == ["table", "wall", "a/2", "b/1"]
    ms, _ = apply_updates([MarkerUpdate("clear", "a")], ms, 10)
    assert list(ms.obstacles) == ["table", "wall", "b/1"]
    ms, _ = apply_updates([MarkerUpdate("clear", "")], ms, 10)
    assert list(ms.obstacles) == ["table", "wall"] and ms.live == set()


def test_replacing_a_marker_keeps_its_slot_and_the_input_set_is_unchanged():
    ms, _ = apply_updates([add("a/1", 0.5), add("a/2")], static_set(), 10)
    new, _ = apply_updates([add("a/1", 0.7)], ms, 10)
    assert list(new.obstacles) == ["table", "wall", "a/1", "a/2"]
    assert new.obstacles["a/1"].pose.position[0] == pytest.approx(0.7)
    assert ms.obstacles["a/1"].pose.position[0] == pytest.approx(0.5)


def test_a_bad_marker_is_refused_alone_with_its_reason_until_replaced_or_deleted():
    ms, refused = apply_updates([add("a/1"), bad("a/2")], static_set(), 10)
    assert refused == ["a/2"] and "a/2" not in ms.obstacles
    assert ms.refused == {"a/2": "obstacles marker 'a/2': scale.x must be positive finite, got nan"}
    fixed, _ = apply_updates([add("a/2")], ms, 10)
    assert fixed.refused == {} and "a/2" in fixed.live
    gone, _ = apply_updates([MarkerUpdate("clear", "a")], ms, 10)
    assert gone.refused == {} and gone.live == set()


def test_max_obstacles_refuses_the_whole_array_before_building_any_marker():
    built = []

    def counted(key: str) -> MarkerUpdate:
        return MarkerUpdate("add", key, lambda: built.append(key) or ball(key))

    ms = static_set()  # 2 static
    with pytest.raises(SceneError, match="would make 5 obstacles, more than max_obstacles 4"):
        apply_updates([counted(f"a/{i}") for i in range(3)], ms, 4)
    assert built == [] and ms.live == set()
    # Refused markers count (the node keeps them as errors), deletes free slots.
    ms, _ = apply_updates([counted("a/0"), bad("a/1")], ms, 4)
    with pytest.raises(SceneError, match="max_obstacles 4"):
        apply_updates([counted("a/2")], ms, 4)
    ms, _ = apply_updates([MarkerUpdate("delete", "a/1"), counted("a/2")], ms, 4)
    assert ms.live == {"a/0", "a/2"}


def test_too_many_markers_is_two_per_obstacle_plus_one():
    assert not too_many_markers(9, 4) and too_many_markers(10, 4)
    assert not too_many_markers(None, 0)


def test_scene_updater_makes_one_new_version_per_applied_array():
    scene = Scene([ball("table")], frame="world")
    up = SceneUpdater(scene, 3)
    assert up.apply([add("a/1"), bad("a/2")]) == ["a/2"]
    assert up.scene.version == scene.version + 1 and up.scene.frame == "world"
    assert [o.name for o in up.scene.obstacles] == ["table", "a/1"]
    assert [o.name for o in scene.obstacles] == ["table"]  # the first scene is not changed
    with pytest.raises(SceneError):
        up.apply([add("b/1"), add("b/2")])
    assert up.scene.version == scene.version + 1
