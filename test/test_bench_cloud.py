"""``bench --obstacles cloud`` in short: the filter sees a box it was never
told of only through the simulated depth camera (the arm in the picture, so
the self-filter runs on every frame) and keeps the true clearance above zero
where the unfiltered nominal runs into the box."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cbf_filter.core.filter.safety_filter import FilterConfig
from cbf_filter.tools.bench.cloud import CloudOptions
from cbf_filter.tools.bench.runner import TrialOptions, bench_world, run_trial

SMALL = CloudOptions(width=160, height=120)


def _trial(method: str):
    cfg = FilterConfig(method=method, samples=138)
    scene, robot, truth, _ = bench_world("box_in_path", cfg)
    return run_trial(robot, scene, cfg, 0, options=TrialOptions(time_limit=2.0, cloud=SMALL),
                     truth_robot=truth)[0]


def test_the_cloud_alone_keeps_the_arm_off_a_box_the_nominal_hits():
    blind = _trial("passthrough")
    assert blind.collided and blind.min_clearance_m < -0.05
    seen = _trial("sampled_cbf")
    assert not seen.collided and seen.min_clearance_m > 0.0
    st = seen.cloud
    assert st.accepted >= 50 and not st.refused  # 30 Hz for 2 s, one period late
    assert min(st.arm_voxels) > 20  # the arm was in every picture, and removed
    assert min(st.voxels) > 100  # the box (and its unseen back, the shadow) was kept
    # the filter only ever knew the cloud: no primitive obstacle pair
    assert seen.trace.path[0] == "fallback"  # waiting for the first cloud


def test_cli_cloud_run_prints_the_ratio_and_writes_json(tmp_path, capsys):
    from cbf_filter.tools.bench import main

    out, page = tmp_path / "b.json", tmp_path / "p.md"
    page.write_text("<!-- BEGIN measured: bench -->\nold\n<!-- END measured -->\n")
    rc = main(["--scene", "box_in_path", "--obstacles", "cloud,primitives", "--trials", "1",
               "--camera", "160x120", "--time-limit", "0.5", "--samples", "138",
               "--no-progress", "--json", str(out), "--write", str(page)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "tick median cloud / primitives" in text and "preprocessing median" in text
    # the written block keeps the cloud's line under the table
    written = page.read_text()
    assert "| box_in_path | sampled_cbf |" in written and "old" not in written
    assert "\n\n- box_in_path / sampled_cbf: cloud 160x120 at 30 Hz" in written
    assert "- box_in_path / sampled_cbf: tick median cloud / primitives" in written
    runs = json.loads(out.read_text())
    cloud = next(r for r in runs if r.get("obstacles") == "cloud")
    prim = next(r for r in runs if r.get("obstacles") is None)
    assert cloud["cloud"]["width"] == 160 and cloud["cloud"]["accepted"] > 0
    assert "cloud" not in prim and "stopped_safely" not in prim["summary"]
    assert np.isfinite(cloud["summary"]["tick_ms_median"])


def test_bad_cloud_options_are_refused():
    with pytest.raises(ValueError, match="camera-rate"):
        CloudOptions(rate_hz=0).validate()
    from cbf_filter.tools.bench import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args(["--scene", "x", "--obstacles", "octomap"])


def _crossing(speed: float):
    cfg = FilterConfig(method="sampled_cbf", samples=138)
    scene, robot, truth, _ = bench_world("person_crossing", cfg)
    opts = CloudOptions(width=160, height=120, max_obstacle_speed=speed)
    return run_trial(robot, scene, cfg, 0, options=TrialOptions(time_limit=6.0, cloud=opts),
                     truth_robot=truth)[0]


def test_the_default_obstacle_speed_keeps_the_arm_off_a_person_only_the_camera_sees():
    """person_crossing (a person walking across the path at up to 0.34 m/s,
    only in the camera's picture): with filter_node's default
    max_obstacle_speed (1.6 m/s) the arm waits and stays clear; assuming the
    points still (0) it walks into the person."""
    from cbf_filter.nodes.filter_params import SPECS
    default = SPECS["max_obstacle_speed"].default
    assert default == pytest.approx(1.6)
    safe = _crossing(default)
    assert not safe.collided and safe.min_clearance_m > 0.0, safe.min_clearance_m
    still = _crossing(0.0)
    assert still.collided and still.min_clearance_m < 0.0, still.min_clearance_m
