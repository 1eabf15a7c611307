"""Tests for cbf_filter.core.obstacles.scene: YAML loading, validation messages, coal shapes,
moving obstacles, meshes and run-time updates."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest
import yaml

from cbf_filter.core.obstacles.scene import (
    CircularMotion,
    LinearOscillation,
    Obstacle,
    Pose,
    Scene,
    SceneError,
    Sinusoid,
    load_scene,
    obstacle_from_marker_fields,
    scene_from_dict,
)

REPO = Path(__file__).resolve().parents[1]
EXAMPLE = REPO / "config" / "scenes" / "example_min.yaml"


def dist(g1, p1: Pose, g2, p2: Pose) -> float:
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    return float(coal.distance(g1, p1.to_coal(), g2, p2.to_coal(), req, res))


def base_dict() -> dict:
    return {
        "name": "t",
        "joints": ["a", "b", "c"],
        "start": [0.0, 0.1, 0.2],
        "waypoints": [[0.1, 0.2, 0.3], [0.0, 0.0, 0.0]],
        "obstacles": [
            {"name": "box0", "shape": "box", "size": [0.1, 0.2, 0.3], "position": [1, 0, 0]},
            {"name": "pillar_2", "shape": "cylinder", "radius": 0.05, "length": 0.4},
        ],
    }


def write(tmp_path: Path, d, name: str = "scene.yaml") -> Path:
    p = tmp_path / name
    p.write_text(d if isinstance(d, str) else yaml.safe_dump(d))
    return p


# --------------------------------------------------------------------------- #
# example file
# --------------------------------------------------------------------------- #
def test_load_example():
    s = load_scene(EXAMPLE)
    assert s.name == "example_min"
    assert s.frame == "base_link"
    assert s.joints == [f"joint_{i}" for i in range(1, 8)]
    np.testing.assert_allclose(s.start, [0, 0.26, 3.14, -2.27, 0, 0.96, 1.57])
    assert len(s.waypoints) == 2 and all(w.shape == (7,) for w in s.waypoints)
    assert s.goal_tolerance == pytest.approx(0.02)
    assert s.time_limit == pytest.approx(30.0)
    assert s.source == str(EXAMPLE)
    assert [o.shape for o in s.obstacles] == ["box", "sphere", "cylinder"]
    table = s.get("table")
    np.testing.assert_allclose(table.size, [1.5, 1.5, 0.05])
    np.testing.assert_allclose(table.pose.position, [0, 0, -0.03])
    # the table top is below z = 0
    assert table.pose.position[2] + table.size[2] / 2 < 0.0
    assert not s.has_moving()
    assert s.version == 0
    for o in s.obstacles:
        assert isinstance(o.geometry(), coal.CollisionGeometry)
        assert o.geometry() is o.geometry()  # cached


def test_defaults_and_roundtrip(tmp_path):
    s = scene_from_dict({"obstacles": [{"shape": "sphere", "radius": 0.1},
                                       {"type": "box", "size": [1, 1, 1]}]})
    assert s.frame == "base_link" and s.joints is None and s.start is None
    assert s.waypoints == [] and s.goal_tolerance == 0.02 and s.time_limit == 30.0
    assert s.names() == ["sphere_0", "box_1"]
    s2 = scene_from_dict(load_scene(EXAMPLE).to_dict())
    assert s2.names() == ["table", "ball", "post"]
    np.testing.assert_allclose(s2.get("post").pose.position, [0.35, -0.35, 0.3])


# --------------------------------------------------------------------------- #
# bad input -> one-line SceneError naming file, entry and field
# --------------------------------------------------------------------------- #
def _obstacle_case(mut):
    d = base_dict()
    mut(d["obstacles"][1])
    return d


BAD_OBSTACLE_CASES = {
    "unknown_shape": (lambda o: o.update(shape="torus"), "shape"),
    "negative_radius": (lambda o: o.update(radius=-0.1), "radius"),
    "zero_length": (lambda o: o.update(length=0.0), "length"),
    "missing_radius": (lambda o: o.pop("radius"), "radius"),
    "nan_radius": (lambda o: o.update(radius=float("nan")), "radius"),
    "inf_length": (lambda o: o.update(length=float("inf")), "length"),
    "string_radius": (lambda o: o.update(radius="0.1"), "radius"),
    "bool_radius": (lambda o: o.update(radius=True), "radius"),
    "position_len": (lambda o: o.update(position=[0, 0]), "position"),
    "position_nan": (lambda o: o.update(position=[0, float("nan"), 0]), "position[1]"),
    "position_str": (lambda o: o.update(position=[0, "x", 0]), "position[1]"),
    "zero_quaternion": (lambda o: o.update(quaternion=[0, 0, 0, 0]), "quaternion"),
    "quaternion_len": (lambda o: o.update(quaternion=[0, 0, 1]), "quaternion"),
    "unknown_key": (lambda o: o.update(raduis=0.1), "raduis"),
    "size_on_cylinder": (lambda o: o.update(size=[1, 1, 1]), "size"),
    "rpy_and_quaternion": (lambda o: o.update(rpy=[0, 0, 0], quaternion=[0, 0, 0, 1]),
                           "quaternion"),
    "motion_bad_freq": (lambda o: o.update(motion={"type": "sinusoid", "amplitude": [0, 0.1, 0],
                                                   "frequency": -1.0}), "motion.frequency"),
    "motion_unknown_key": (lambda o: o.update(motion={"type": "sinusoid", "amplitude": [0, 1, 0],
                                                      "frequency": 1, "phse": 0}), "motion.phse"),
    "motion_type": (lambda o: o.update(motion={"type": "zigzag", "frequency": 1}), "motion.type"),
}


@pytest.mark.parametrize("case", sorted(BAD_OBSTACLE_CASES))
def test_bad_obstacle_field(tmp_path, case):
    mut, fld = BAD_OBSTACLE_CASES[case]
    p = write(tmp_path, _obstacle_case(mut), f"{case}.yaml")
    with pytest.raises(SceneError) as ei:
        load_scene(p)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(str(p) + ": "), msg
    assert "obstacles[1]" in msg and "'pillar_2'" in msg, msg
    assert f"'{fld}'" in msg, msg


def test_message_format_exact(tmp_path):
    d = base_dict()
    d["obstacles"][1]["radius"] = -0.1
    p = write(tmp_path, d, "foo.yaml")
    with pytest.raises(SceneError) as ei:
        load_scene(p)
    assert str(ei.value) == (f"{p}: obstacles[1] (name 'pillar_2'): field 'radius' must be a "
                             "positive finite number, got -0.1")


def test_bad_box_size(tmp_path):
    d = base_dict()
    d["obstacles"][0]["size"] = [0.1, 0.0, 0.3]
    p = write(tmp_path, d)
    with pytest.raises(SceneError, match=r"obstacles\[0\] \(name 'box0'\): field 'size\[1\]'"):
        load_scene(p)
    d["obstacles"][0]["size"] = [0.1, 0.3]
    p = write(tmp_path, d)
    with pytest.raises(SceneError, match=r"obstacles\[0\].*'size'.*3"):
        load_scene(p)


def test_default_name_in_message(tmp_path):
    d = base_dict()
    d["obstacles"].append({"shape": "sphere", "radius": float("nan")})
    p = write(tmp_path, d)
    with pytest.raises(SceneError, match=r"obstacles\[2\] \(name 'sphere_2'\): field 'radius'"):
        load_scene(p)


def test_duplicate_names(tmp_path):
    d = base_dict()
    d["obstacles"].append({"name": "box0", "shape": "sphere", "radius": 0.1})
    p = write(tmp_path, d)
    with pytest.raises(SceneError) as ei:
        load_scene(p)
    msg = str(ei.value)
    assert str(p) in msg and "obstacles[2]" in msg and "'box0'" in msg
    assert "'name'" in msg and "obstacles[0]" in msg


@pytest.mark.parametrize("key,value,fld", [
    ("start", [0.0, 0.1], "start"),                         # wrong length vs joints
    ("start", [0.0, float("nan"), 0.2], "start[1]"),
    ("waypoints", [[0, 0, 0], [0, 0]], "waypoints[1]"),
    ("waypoints", [[0, 0, "x"]], "waypoints[0][2]"),
    ("goal_tolerance", -1.0, "goal_tolerance"),
    ("time_limit", 0, "time_limit"),
    ("frame", "", "frame"),
    ("joints", "joint_1", "joints"),
    ("obstacles", {"a": 1}, "obstacles"),
    ("obstacels", [], "obstacels"),                         # unknown top-level key
])
def test_bad_top_level(tmp_path, key, value, fld):
    d = base_dict()
    d[key] = value
    p = write(tmp_path, d)
    with pytest.raises(SceneError) as ei:
        load_scene(p)
    msg = str(ei.value)
    assert msg.startswith(str(p) + ": ") and f"'{fld}'" in msg and "\n" not in msg, msg


def test_waypoints_consistent_without_joints():
    d = base_dict()
    del d["joints"]
    d["waypoints"] = [[0, 0, 0], [0, 0, 0, 0]]
    with pytest.raises(SceneError, match=r"<dict>: field 'waypoints\[1\]'"):
        scene_from_dict(d)


def test_yaml_syntax_error_reports_line(tmp_path):
    text = textwrap.dedent("""\
        name: t
        obstacles:
          - name: a
            shape: sphere
            radius: [0.1
          - name: b
        """)
    p = write(tmp_path, text)
    with pytest.raises(SceneError) as ei:
        load_scene(p)
    msg = str(ei.value)
    assert msg.startswith(str(p)) and "YAML syntax error" in msg and "line 6" in msg, msg
    assert "\n" not in msg


def test_file_not_found(tmp_path):
    p = tmp_path / "nope.yaml"
    with pytest.raises(SceneError, match=r"nope\.yaml: scene file not found"):
        load_scene(p)


def test_not_a_mapping_and_empty(tmp_path):
    with pytest.raises(SceneError, match="must be a mapping"):
        load_scene(write(tmp_path, "- 1\n- 2\n"))
    with pytest.raises(SceneError, match="empty"):
        load_scene(write(tmp_path, "# nothing\n"))
    with pytest.raises(SceneError, match=r"obstacles\[0\]: must be a mapping"):
        scene_from_dict({"obstacles": ["sphere"]})


# --------------------------------------------------------------------------- #
# coal geometry sizes and conventions
# --------------------------------------------------------------------------- #
def test_sphere_distance():
    a = Obstacle("a", "sphere", Pose.identity(), radius=0.1)
    b = Obstacle("b", "sphere", Pose([0.5, 0, 0]), radius=0.2)
    assert dist(a.geometry(), a.pose, b.geometry(), b.pose) == pytest.approx(0.2, abs=1e-9)


def test_capsule_length_is_full_length():
    r, L = 0.05, 0.4
    cap = Obstacle("c", "capsule", Pose.identity(), radius=r, length=L)
    tiny = coal.Sphere(1e-9)
    d = dist(cap.geometry(), cap.pose, tiny, Pose([0, 0, L / 2 + r + 0.1]))
    assert d == pytest.approx(0.1, abs=1e-6)
    assert cap.geometry().halfLength == pytest.approx(L / 2)
    assert cap.bounding_radius() == pytest.approx(L / 2 + r)


def test_cylinder_box_sizes_and_rotation():
    cyl = Obstacle("c", "cylinder", Pose.identity(), radius=0.1, length=0.6)
    tiny = coal.Sphere(1e-9)
    assert dist(cyl.geometry(), cyl.pose, tiny, Pose([0, 0, 0.5])) == pytest.approx(0.2, abs=1e-6)
    assert dist(cyl.geometry(), cyl.pose, tiny, Pose([0.5, 0, 0])) == pytest.approx(0.4, abs=1e-6)
    # rotated by 90° about y: the axis now lies along x
    cyl_r = Obstacle("c", "cylinder", Pose.from_xyz_rpy([0, 0, 0], [0, math.pi / 2, 0]),
                     radius=0.1, length=0.6)
    assert dist(cyl_r.geometry(), cyl_r.pose, tiny, Pose([0.5, 0, 0])) == pytest.approx(0.2, abs=1e-6)
    box = Obstacle("b", "box", Pose([0, 0, -0.03]), size=[1.5, 1.5, 0.05])
    assert dist(box.geometry(), box.pose, tiny, Pose([0, 0, 0.1])) == pytest.approx(0.105, abs=1e-6)
    assert box.bounding_radius() == pytest.approx(0.5 * math.sqrt(1.5**2 * 2 + 0.05**2))


def test_bounding_radius_encloses_shape():
    rng = np.random.default_rng(0)
    tiny = coal.Sphere(1e-9)
    obs = [
        Obstacle("b", "box", Pose.identity(), size=[0.3, 0.1, 0.5]),
        Obstacle("s", "sphere", Pose.identity(), radius=0.2),
        Obstacle("c", "cylinder", Pose.identity(), radius=0.1, length=0.5),
        Obstacle("k", "capsule", Pose.identity(), radius=0.1, length=0.5),
        Obstacle("e", "ellipsoid", Pose.identity(), radii=[0.1, 0.2, 0.3]),
    ]
    for o in obs:
        R = o.bounding_radius()
        for _ in range(20):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            # a point just outside the bounding sphere is outside the shape
            assert dist(o.geometry(), o.pose, tiny, Pose(u * (R + 1e-4))) > 0.0, o.shape
    assert obs[0].bounding_radius() == pytest.approx(0.5 * math.sqrt(0.09 + 0.01 + 0.25))


def test_pose_conversions():
    rpy = [0.1, -0.4, 2.0]
    p = Pose.from_xyz_rpy([1, 2, 3], rpy)
    np.testing.assert_allclose(p.rotation(), pin.rpy.rpyToMatrix(*rpy), atol=1e-12)
    np.testing.assert_allclose(p.to_se3().rotation, p.rotation(), atol=1e-12)
    np.testing.assert_allclose(p.to_se3().translation, [1, 2, 3])
    T = p.to_coal()
    np.testing.assert_allclose(T.getRotation(), p.rotation(), atol=1e-12)
    np.testing.assert_allclose(T.getTranslation(), [1, 2, 3])
    q = Pose([0, 0, 0], [0, 0, 2.0, 0])  # normalised
    np.testing.assert_allclose(q.quaternion, [0, 0, 1, 0])
    np.testing.assert_allclose(q.rotation(), np.diag([-1, -1, 1]), atol=1e-12)
    with pytest.raises(SceneError):
        Pose([0, 0, 0], [0, 0, 0, 0])
    np.testing.assert_allclose(Pose.from_marker([0, 0, 0], [0, 0, 0, 0]).rotation(), np.eye(3))


def test_yaml_orientation_forms():
    s = scene_from_dict({"obstacles": [
        {"name": "a", "shape": "sphere", "radius": 0.1, "rpy": [0, 0, math.pi / 2]},
        {"name": "b", "shape": "sphere", "radius": 0.1,
         "quaternion": [0, 0, math.sin(math.pi / 4), math.cos(math.pi / 4)]},
    ]})
    np.testing.assert_allclose(s.obstacles[0].pose.rotation(), s.obstacles[1].pose.rotation(),
                               atol=1e-12)
    np.testing.assert_allclose(s.obstacles[0].pose.rotation() @ [1, 0, 0], [0, 1, 0], atol=1e-12)


# --------------------------------------------------------------------------- #
# motion
# --------------------------------------------------------------------------- #
def _fd_speed(ob: Obstacle, ts: np.ndarray, h: float = 1e-5) -> np.ndarray:
    return np.array([np.linalg.norm(ob.pose_at(t + h).position - ob.pose_at(t - h).position)
                     / (2 * h) for t in ts])


def test_sinusoid_motion():
    s = scene_from_dict({"obstacles": [{
        "name": "m", "shape": "sphere", "radius": 0.05, "position": [0.5, 0, 0.3],
        "motion": {"type": "sinusoid", "amplitude": [0, 0.05, 0], "frequency": 0.2,
                   "phase": 0.3}}]})
    ob = s.obstacles[0]
    assert s.has_moving() and isinstance(ob.motion, Sinusoid)
    for t in (0.0, 0.7, 1.25, 3.0):
        expect = np.array([0.5, 0.05 * math.sin(2 * math.pi * 0.2 * t + 0.3), 0.3])
        np.testing.assert_allclose(ob.pose_at(t).position, expect, atol=1e-12)
        np.testing.assert_allclose(s.poses_at(t)[0].position, expect, atol=1e-12)
    np.testing.assert_allclose(ob.pose_at(1.0).quaternion, ob.pose.quaternion)
    ts = np.linspace(0, 10, 400)
    fd = _fd_speed(ob, ts)
    vmax = ob.motion.max_speed()
    assert vmax == pytest.approx(2 * math.pi * 0.2 * 0.05)
    assert np.all(fd <= vmax + 1e-6)
    assert fd.max() > 0.99 * vmax  # tight for a single-phase sinusoid
    assert s.max_obstacle_speed() == pytest.approx(vmax)


def test_linear_and_circular_motion():
    lin = LinearOscillation(axis=[0, 3, 4], amplitude=0.1, frequency=0.5, phase=0.0)
    np.testing.assert_allclose(lin.offset(0.5), [0, 0.06, 0.08], atol=1e-12)  # sin(pi/2) = 1
    circ = CircularMotion(radius=0.2, frequency=0.25, normal=[0, 0, 1])
    for t in np.linspace(0, 4, 9):
        off = circ.offset(t)
        assert np.linalg.norm(off) == pytest.approx(0.2) and off[2] == pytest.approx(0.0)
    np.testing.assert_allclose(circ.offset(1.0), [0, 0.2, 0], atol=1e-12)  # quarter turn
    for m in (lin, circ, Sinusoid([0.1, 0.1, 0], 0.5, [math.pi / 2, 0, 0])):
        ob = Obstacle("o", "sphere", Pose.identity(), radius=0.1, motion=m)
        fd = _fd_speed(ob, np.linspace(0, 5, 300))
        assert np.all(fd <= m.max_speed() + 1e-6)
        assert np.all([np.linalg.norm(m.offset(t)) <= m.max_displacement() + 1e-12
                       for t in np.linspace(0, 5, 50)])
        np.testing.assert_allclose(m.velocity(0.3), (m.offset(0.3 + 1e-6) - m.offset(0.3 - 1e-6))
                                   / 2e-6, atol=1e-6)
    # YAML forms
    s = scene_from_dict({"obstacles": [
        {"name": "l", "shape": "sphere", "radius": 0.1,
         "motion": {"type": "linear", "axis": [1, 0, 0], "amplitude": 0.1, "frequency": 1}},
        {"name": "c", "shape": "sphere", "radius": 0.1,
         "motion": {"type": "circular", "radius": 0.1, "frequency": 1, "normal": [1, 0, 0]}},
    ]})
    assert isinstance(s.obstacles[0].motion, LinearOscillation)
    assert isinstance(s.obstacles[1].motion, CircularMotion)
    assert abs(s.obstacles[1].pose_at(0.3).position[0]) < 1e-12  # circle in the y-z plane


def test_static_pose_at():
    ob = Obstacle("s", "sphere", Pose([1, 2, 3]), radius=0.1)
    assert ob.pose_at(5.0) is ob.pose and ob.max_speed() == 0.0 and not ob.is_moving


def test_se3_at_is_pose_at_to_se3_bit_for_bit():
    """The filter's per-tick placements (se3_at) equal pose_at(t).to_se3()
    exactly, static or moving, also after the pose is replaced."""
    rng = np.random.default_rng(2)
    quat = rng.normal(size=4)  # not normalised: Pose normalises, pose_at again
    moving = Obstacle("m", "sphere", Pose([0.1, 0.2, 0.3], quat), radius=0.1,
                      motion=Sinusoid([0.1, 0.05, 0], 0.7, [0.3, 0, 1.0]))
    static = Obstacle("s", "box", Pose([1, 2, 3], quat[::-1]), size=[0.1, 0.2, 0.3])
    for ob in (moving, static):
        for t in rng.uniform(-10, 10, 200):
            a, b = ob.pose_at(t).to_se3(), ob.se3_at(t)
            assert np.array_equal(a.rotation, b.rotation)
            assert np.array_equal(a.translation, b.translation)
        ob.pose = Pose([0.0, 0.0, 1.0], rng.normal(size=4))  # a new pose: a new rotation
        a, b = ob.pose_at(1.5).to_se3(), ob.se3_at(1.5)
        assert np.array_equal(a.rotation, b.rotation) and np.array_equal(a.translation, b.translation)


# --------------------------------------------------------------------------- #
# mesh
# --------------------------------------------------------------------------- #
@pytest.mark.parametrize("ext", ["stl", "obj"])
def test_mesh_obstacle_convex_hull(tmp_path, ext):
    import trimesh

    mesh_dir = tmp_path / "meshes"
    mesh_dir.mkdir()
    cube = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    cube.export(mesh_dir / f"cube.{ext}")
    d = {"obstacles": [{"name": "m", "shape": "mesh", "mesh": f"meshes/cube.{ext}",
                        "position": [0, 0, 0]},
                       {"name": "m2", "shape": "mesh", "path": f"meshes/cube.{ext}",
                        "scale": 2.0, "position": [2, 0, 0]}]}
    p = write(tmp_path, d)
    s = load_scene(p)
    m, m2 = s.obstacles
    assert m.path == str(mesh_dir / f"cube.{ext}")
    assert isinstance(m.geometry(), coal.Convex)
    ball = coal.Sphere(0.1)
    assert dist(m.geometry(), m.pose, ball, Pose([0.5, 0, 0])) == pytest.approx(0.3, abs=1e-6)
    # penetration is negative (signed distance)
    assert dist(m.geometry(), m.pose, ball, Pose([0.15, 0, 0])) == pytest.approx(-0.05, abs=1e-6)
    assert m.bounding_radius() == pytest.approx(0.1 * math.sqrt(3))
    # scaled x2: half-width 0.2
    assert dist(m2.geometry(), m2.pose, ball, Pose([2.5, 0, 0])) == pytest.approx(0.2, abs=1e-6)


def test_mesh_hull_of_nonconvex(tmp_path):
    import trimesh

    a = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    b = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    b.apply_translation([0.6, 0, 0])
    trimesh.util.concatenate([a, b]).export(tmp_path / "two.stl")
    ob = Obstacle("two", "mesh", Pose.identity(), path=str(tmp_path / "two.stl"))
    # the gap between the two cubes is filled by the hull
    assert dist(ob.geometry(), ob.pose, coal.Sphere(0.01), Pose([0.3, 0, 0])) < 0.0


def test_mesh_errors(tmp_path):
    d = {"obstacles": [{"name": "m", "shape": "mesh", "mesh": "missing.stl"}]}
    p = write(tmp_path, d)
    with pytest.raises(SceneError, match=r"obstacles\[0\] \(name 'm'\): field 'mesh'.*not found"):
        load_scene(p)
    (tmp_path / "junk.stl").write_bytes(b"\x00garbage")
    d = {"obstacles": [{"name": "m", "shape": "mesh", "path": "junk.stl"}]}
    p = write(tmp_path, d)
    with pytest.raises(SceneError, match=r"scene\.yaml: obstacles\[0\] \(name 'm'\): field 'path'"):
        load_scene(p)
    import trimesh
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(tmp_path / "cube.stl")
    d = {"obstacles": [{"name": "m", "shape": "mesh", "path": "cube.stl", "scale": [1, 0, 1]}]}
    with pytest.raises(SceneError, match=r"field 'scale\[1\]'"):
        load_scene(write(tmp_path, d))


# --------------------------------------------------------------------------- #
# run-time updates
# --------------------------------------------------------------------------- #
def test_version_increments():
    s = load_scene(EXAMPLE)
    v = s.version
    s.add_or_replace(Obstacle("new", "sphere", Pose([1, 1, 1]), radius=0.1))
    assert s.version == v + 1 and s.names()[-1] == "new"
    s.add_or_replace(Obstacle("ball", "sphere", Pose([0, 0, 1]), radius=0.2))
    assert s.version == v + 2
    assert s.names() == ["table", "ball", "post", "new"]  # replaced in place
    assert s.get("ball").radius == 0.2
    assert s.remove("post") is True and s.version == v + 3
    assert s.remove("post") is False and s.version == v + 3
    s.clear()
    assert s.version == v + 4 and len(s) == 0
    assert s.poses_at(0.0) == []
    with pytest.raises(TypeError):
        s.add_or_replace("not an obstacle")


def test_scene_constructor_rejects_duplicates():
    a = Obstacle("a", "sphere", Pose.identity(), radius=0.1)
    with pytest.raises(SceneError, match="duplicates"):
        Scene(obstacles=[a, Obstacle("a", "box", Pose.identity(), size=[1, 1, 1])])


def test_obstacle_direct_validation():
    with pytest.raises(SceneError, match=r"obstacle 'x': field 'radius'"):
        Obstacle("x", "sphere", Pose.identity(), radius=-1.0)
    with pytest.raises(SceneError, match=r"missing field 'length'"):
        Obstacle("x", "capsule", Pose.identity(), radius=0.1)
    with pytest.raises(SceneError, match=r"field 'shape'"):
        Obstacle("x", "torus", Pose.identity())


# --------------------------------------------------------------------------- #
# markers
# --------------------------------------------------------------------------- #
def test_marker_conversion():
    pose = Pose([0.1, 0.2, 0.3])
    cube = obstacle_from_marker_fields("ns/1", "CUBE", (0.1, 0.2, 0.3), pose)
    assert cube.shape == "box" and np.allclose(cube.size, [0.1, 0.2, 0.3])
    sph = obstacle_from_marker_fields("ns/2", 2, (0.2, 0.2, 0.2), pose)
    assert sph.shape == "sphere" and sph.radius == pytest.approx(0.1)
    ell = obstacle_from_marker_fields("ns/3", "sphere", (0.2, 0.4, 0.6), pose)
    assert ell.shape == "ellipsoid" and np.allclose(ell.radii, [0.1, 0.2, 0.3])
    tiny = coal.Sphere(1e-9)
    assert dist(ell.geometry(), ell.pose, tiny, Pose([0.1, 0.2, 0.3 + 0.5])) == pytest.approx(
        0.2, abs=1e-6)
    cyl = obstacle_from_marker_fields("ns/4", "CYLINDER", (0.2, 0.2, 1.0), pose)
    assert cyl.shape == "cylinder" and cyl.radius == pytest.approx(0.1)
    assert cyl.length == pytest.approx(1.0)


@pytest.mark.parametrize("mtype,scale,needle", [
    ("CUBE", (float("nan"), 1, 1), "scale.x must be positive finite, got nan"),
    ("SPHERE", (1, -1, 1), "scale.y must be positive finite"),
    ("CYLINDER", (1, 1, 0), "scale.z must be positive finite"),
    ("CYLINDER", (0.2, 0.3, 1), "scale.y"),
    ("ARROW", (1, 1, 1), "type"),
    (7, (1, 1, 1), "type"),
])
def test_marker_errors(mtype, scale, needle):
    with pytest.raises(SceneError) as ei:
        obstacle_from_marker_fields("ns/3", mtype, scale, Pose.identity())
    msg = str(ei.value)
    assert msg.startswith("obstacles marker 'ns/3': ") and needle in msg, msg


def test_flat_mesh_is_rejected(tmp_path):
    import trimesh

    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
                           faces=[[0, 1, 2], [0, 2, 3]])
    flat.export(tmp_path / "flat.stl")
    d = {"obstacles": [{"name": "f", "shape": "mesh", "path": "flat.stl"}]}
    with pytest.raises(SceneError) as ei:
        load_scene(write(tmp_path, d))
    msg = str(ei.value)
    assert "obstacles[0] (name 'f'): field 'path'" in msg and "\n" not in msg, msg
