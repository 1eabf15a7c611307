"""Benchmark plumbing: follower, perturbation, JSON keys, CVXPY equivalence."""

import json

import numpy as np
import pytest

from cbf_filter.tools.bench import main
from cbf_filter.tools.bench.runner import (FollowerConfig, WaypointFollower, perturbed_scene,
                                     rigid_group)
from cbf_filter.core.paths import scene_path
from cbf_filter.core.obstacles.scene import load_scene


def test_follower_switches_and_scales():
    wps = [np.array([1.0, 0.0]), np.array([1.0, 1.0])]
    f = WaypointFollower(wps, np.array([1.0, 1.0]), np.array([False, False]), 0.02,
                         FollowerConfig(kp=1.0, velocity_scale=0.5, switch_tolerance=0.05))
    u = f.command(np.zeros(2), 0.0)
    assert np.allclose(u, [0.5, 0.0])  # scaled into the 0.5 box, direction kept
    f.command(np.array([0.97, 0.0]), 0.1)
    assert f.k == 1
    assert not f.arrived(np.array([0.97, 0.0])) and f.arrived(np.array([1.0, 0.99]))


def test_follower_switches_on_stall_but_never_past_the_last():
    wps = [np.array([1.0]), np.array([2.0])]
    f = WaypointFollower(wps, np.array([1.0]), np.array([False]), 0.01,
                         FollowerConfig(stall_time=1.0))
    q = np.array([0.0])
    for k in range(30):
        f.command(q, 0.1 * k)  # never moves: stalled
    assert f.k == 1
    for k in range(30, 80):
        f.command(q, 0.1 * k)
    assert f.k == 1


def test_continuous_joint_error_goes_the_short_way():
    f = WaypointFollower([np.array([3.1])], np.array([10.0]), np.array([True]), 0.01,
                         FollowerConfig(velocity_scale=1.0))
    assert f.command(np.array([-3.1]), 0.0)[0] < 0


def test_rigid_groups_move_together():
    assert rigid_group("board_top") == rigid_group("board_left") == "board"
    assert rigid_group("shelf_side_left") == "shelf"
    assert rigid_group("ball_3") == "ball_3" and rigid_group("desk") == "desk"
    scene = load_scene(scene_path("window"))
    p = perturbed_scene(scene, np.random.default_rng(1), 0.005)
    shifts = {o.name: p.get(o.name).pose.position - o.pose.position for o in scene.obstacles}
    assert np.allclose(shifts["board_top"], shifts["board_bottom"])
    assert all(np.linalg.norm(s) <= 0.005 + 1e-12 for s in shifts.values())
    mv = load_scene(scene_path("window_moving"))
    pm = perturbed_scene(mv, np.random.default_rng(1), 0.005)
    assert np.allclose(pm.get("ball_1").pose.position, mv.get("ball_1").pose.position)


def test_bench_main_json_keys(tmp_path):
    out = tmp_path / "r.json"
    # 2 s of the trial: every key is there as for the whole run (the scene's own
    # time limit is run by test_bench_table_of_scenes_and_methods)
    rc = main(["--scene", "window", "--method", "passthrough", "--trials", "1", "--seed", "3",
               "--json", str(out), "--no-progress", "--plot", str(tmp_path / "r.png"),
               "--time-limit", "2"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert {"scene", "method", "robot", "trials", "summary"} <= set(d)
    t = d["trials"][0]
    assert {"seed", "success", "collided", "min_clearance_m", "time_to_goal_s", "ticks", "tick_ms",
            "fast_path_share", "fallbacks"} <= set(t)
    assert set(t["tick_ms"]) >= {"median", "p99", "max"}
    assert set(d["summary"]) == {"success_rate", "collision_rate", "min_clearance_m",
                                 "tick_ms_median", "tick_ms_p99", "constructed_tick_ms_p99",
                                 "constructed_ticks", "kept_ticks", "load_s",
                                 "tick_cpu_ms_median", "tick_cpu_ms_p99"}
    assert 0 < d["summary"]["tick_cpu_ms_median"] <= d["summary"]["tick_cpu_ms_p99"]
    assert d["robot_name"] == "gen3" and d["collision_geometry"] == "primitives"
    assert d["summary"]["constructed_ticks"] == d["summary"]["kept_ticks"] == 0  # passthrough
    assert 0 < d["summary"]["load_s"] < 60
    assert t["seed"] == 3 and (tmp_path / "r.png").stat().st_size > 0
    assert d["follower"] == {"replan": False} and t["replans"] == 0
    # --replan reaches the follower (passthrough never stalls: the arm goes
    # where it is told, through the board, so there is nothing to replan; the
    # first 2 s of the trial show that as well as the whole run).
    rc = main(["--scene", "window", "--method", "passthrough", "--trials", "1", "--seed", "3",
               "--json", str(out), "--no-progress", "--replan", "--time-limit", "2"])
    d = json.loads(out.read_text())
    assert rc == 0 and d["follower"] == {"replan": True} and d["trials"][0]["replans"] == 0


def test_bench_table_of_scenes_and_methods(tmp_path, capsys):
    """A comma list of scenes and methods runs each and prints one table, the
    first row being the timing reference (ratio 1.00)."""
    out = tmp_path / "r.json"
    rc = main(["--scene", "window,ur5_block", "--method", "passthrough", "--trials", "1",
               "--json", str(out), "--no-progress"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert [(o["scene"], o["robot_name"], o["collision_geometry"]) for o in d] == [
        ("window", "gen3", "primitives"), ("ur5_block", "ur5", "hull")]
    table = [l for l in capsys.readouterr().out.splitlines() if l.startswith("| ")]
    assert len(table) == 3 and "| window | passthrough | 0/1 | 1/1 |" in table[1]
    assert table[1].split("|")[-3].strip() == "1.00"
    doc = tmp_path / "bench.md"  # --write puts that table into the page's block
    doc.write_text("<!-- BEGIN measured: other arms -->\nold\n<!-- END measured -->\n")
    assert main(["--scene", "window,ur5_block", "--method", "passthrough", "--trials", "1",
                 "--no-progress", "--write", str(doc), "--block", "other arms"]) == 0
    page = doc.read_text()
    assert "old" not in page and "| window | passthrough | 0/1 | 1/1 |" in page
    assert "`cbf-filter bench --scene window,ur5_block" in page and "--write" not in page
    assert main(["--scene", "window", "--method", "passthrough", "--trials", "1",
                 "--no-progress", "--write", str(doc)]) == 2  # one run: no table to write
    assert "--write needs a table" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:
        main(["--scene", "window", "--method", "sampled_cbf,bogus"])
    assert e.value.code == 2


def test_bench_main_rejects_bad_input(capsys):
    assert main(["--method", "passthrough"]) == 2
    with pytest.raises(SystemExit):
        main(["--scene", "window", "--set", "nonsense=1"])


@pytest.mark.parametrize("structure", ["aligned", "full"])
@pytest.mark.parametrize("style", ["per_scenario", "vectorised"])
def test_cvxpy_formulation_has_the_builders_optimum(structure, style):
    from cbf_filter.tools.bench.timing import cvxpy_construct, time_builder, window_samples
    Y, hh, hc, *_ = window_samples(138)
    _, res = time_builder(Y, hh, hc, structure, 1e-8, 1)
    d_cvx, _, status = cvxpy_construct(Y, hh, hc, structure, 1e-8, style=style)
    assert res.ok and status == "optimal"
    assert abs(res.barrier.d - d_cvx) <= 1e-5 * max(1.0, abs(d_cvx))


def test_cloud_paired_by_path_counts_shares_and_medians(capsys):
    """The by-path table of ``bench.cloud_paired``: each path's share of the
    ticks and median per kind, and their ratio (a path one kind lacks: '-')."""
    from types import SimpleNamespace

    from cbf_filter.tools.bench.cloud_paired import path_label, print_by_path

    def tick(path, reason):
        return path_label(SimpleNamespace(path=path, reason=reason))

    assert tick("fast", "ball clear (bound)") == "fast (bound)"
    assert tick("fast", "all samples clear") == "fast (samples)"
    assert tick("constructed", "barrier active") == "constructed"
    labels = {("current", "cloud"): ["fast (bound)"] * 3 + ["fallback"],
              ("current", "prim"): ["fast (bound)", "fast (bound)"]}
    best = {("current", "cloud"): np.array([1.0, 2.0, 3.0, 9.0]),
            ("current", "prim"): np.array([0.5, 1.5])}
    print_by_path(best, labels)
    rows = {line.split("|")[0].strip(): line for line in capsys.readouterr().out.splitlines()}
    assert "75.0 %   2.000" in rows["fast (bound)"] and "100.0 %   1.000" in rows["fast (bound)"]
    assert rows["fast (bound)"].rstrip().endswith("2.00")
    assert "25.0 %   9.000" in rows["fallback"] and rows["fallback"].rstrip().endswith("nan")


def test_bench_arm_acceleration_runs_the_lagging_arm_and_reports_its_peaks(tmp_path, capsys):
    """``--arm-acceleration inf,2``: the first row commands steps no arm makes
    (the instant model), the second stays within 2 rad/s² (the filter was
    told, passthrough clips into the rate box); a joint_limits file is read
    for the robot's joints."""
    out = tmp_path / "r.json"
    doc = tmp_path / "page.md"
    doc.write_text("# page\n\n<!-- BEGIN measured: acceleration limits -->\nold\n"
                   "<!-- END measured -->\n\nafter\n")
    rc = main(["--scene", "window", "--method", "passthrough", "--trials", "1",
               "--time-limit", "1", "--arm-acceleration", "inf,2", "--json", str(out),
               "--no-progress", "--write", str(doc)])
    assert rc == 0
    inf, two = json.loads(out.read_text())
    page = doc.read_text()  # the printed table, stamped with the command that reruns it
    assert "\nold\n" not in page and page.endswith("after\n") and "| window | passthrough |" in page
    assert "`cbf-filter bench --scene window --method passthrough" in page
    assert "--write" not in page and " at `" in page and "cores" in page
    assert inf["summary"]["peak_accel"] > 10.0 and two["summary"]["peak_accel"] <= 2.0 + 1e-9
    assert two["summary"]["peak_accel_ratio"] <= 1.0 + 1e-9
    assert two["arm_acceleration"]["filter_told"] and two["config"]["acceleration"] == [2.0] * 7
    assert inf["config"]["acceleration"] == []  # the instant-velocity model: nothing to tell
    table = [l for l in capsys.readouterr().out.splitlines() if l.startswith("| window")]
    assert len(table) == 2 and "| 2 | yes |" in table[1]
    rc = main(["--scene", "window", "--method", "passthrough", "--trials", "1", "--time-limit",
               "0.2", "--arm-acceleration", "config/gen3_joint_limits.yaml", "--filter-limits",
               "none", "--json", str(out), "--no-progress"])
    d = json.loads(out.read_text())
    assert rc == 0 and d["arm_acceleration"]["acceleration"] == [8.6] * 7
    assert not d["arm_acceleration"]["filter_told"] and d["config"]["acceleration"] == []
    assert d["summary"]["peak_accel_ratio"] > 1.0  # not told: it commands what the arm cannot
