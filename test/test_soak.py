"""The soak (``cbf-filter soak``) in a CI-sized version (issue 7).

The full run is ``cbf-filter soak --ticks 100000 --scene window_moving``
(README "Safety guarantees" has its figures). Here: 3 000 ticks (30 s of
simulated time at 100 Hz) on the same scene with random commands, random
obstacle jitter, scene changes and injected garbage, with a reduced sample
count (``SAMPLES`` = 138, the risk-0.5 row of Table II, instead of the 368
that the default risk 0.2 gives) to keep the test
well under a minute on a shared 2-core machine. The checks are the soak's
own: no collision by the ground-truth check, no NaN, nothing over the limits,
no garbage leaked, and memory that stays flat after warm-up.
"""
from __future__ import annotations

import json

import pytest

from cbf_filter.tools import soak
from cbf_filter.tools.soak import SoakOptions, run_soak

TICKS = 3000
WARMUP = 800

SAMPLES = 138  # Table II: risk 0.5 (the default risk 0.2 gives 368)
#: RSS growth allowed between the end of warm-up and the end of the run. The
#: allocator keeps some freed memory and numpy/coal caches settle late
#: (0.18 MB measured over these 2 200 ticks); a per-tick leak of 1.4 kB adds 3 MB.
RSS_GROWTH_MB = 3.0


@pytest.fixture(scope="module")
def report():
    r = run_soak(SoakOptions(ticks=TICKS, samples=SAMPLES, seed=7, substeps=2, progress=False,
                             warmup=WARMUP))
    print(soak.format_report(r))
    return r


def test_soak_outputs_are_valid(report):
    assert report["ticks"] == TICKS
    assert report["nan_outputs"] == 0
    assert report["over_limit_outputs"] == 0
    assert report["garbage_leaked"] == 0


def test_soak_has_no_collision(report):
    assert report["collision_ticks"] == 0, (report["first_collision_ticks"],
                                            report["collision_pairs"])
    assert report["ok"]


def test_soak_exercises_the_filter(report):
    """Not vacuous: the arm works near the obstacles, garbage was injected and
    the scene changed under the filter."""
    assert report["paths"].get("constructed", 0) > TICKS // 25
    assert report["garbage_injected"] > 0
    assert report["fallbacks"] >= report["garbage_injected"]
    assert report["scene_changes"] > 0
    assert report["min_true_h_m"] < 0.02


def test_soak_memory_is_flat(report):
    m = report["memory"]
    assert m["rss_growth_after_warmup_mb"] < RSS_GROWTH_MB, m


def test_ground_truth_check_detects_collisions():
    """Without filtering (passthrough) the same loop does collide: the check
    is not blind (300 ticks: the first collision comes at tick 40)."""
    r = run_soak(SoakOptions(ticks=300, method="passthrough", seed=7, progress=False,
                             bad_rate=0.0))
    assert r["collision_ticks"] > 0
    assert not r["ok"]


def test_cli_main(tmp_path, capsys):
    out = tmp_path / "soak.json"
    page = tmp_path / "page.md"
    page.write_text("# page\n\n<!-- BEGIN measured: soak -->\nold\n<!-- END measured -->\nafter\n")
    code = soak.main(["--ticks", "30", "--scene", "example_min", "--samples", "20",
                      "--no-progress", "--json", str(out), "--write", str(page)])
    data = json.loads(out.read_text())
    assert code == 0, data  # a seeded 30-tick soak: no collision, NaN or leak (exit 1 if any)
    assert data["ticks"] == 30 and data["ok"]
    assert "tick time" in capsys.readouterr().out
    text = page.read_text()  # the figures replace the block, stamped with the command
    assert "old" not in text and text.endswith("<!-- END measured -->\nafter\n")
    assert "| collision ticks (true h < 0) | 0 |" in text
    assert f"| min true h | {data['min_true_h_m'] * 1e3:.2f} mm |" in text
    assert "`cbf-filter soak --ticks 30 --scene example_min --samples 20 --no-progress --json " \
        f"{out}` at `" in text
    assert soak.main(["--ticks", "0"]) == 2
    assert soak.main(["--ticks", "5", "--set", "nonsense=1", "--no-progress"]) == 2
    assert soak.main(["--ticks", "5", "--set", "verify_rounds=abc", "--no-progress"]) == 2
    assert soak.main(["--ticks", "5", "--scene", "example_min", "--samples", "20", "--set",
                      "verify_rounds=1", "--no-progress"]) == 0
    assert soak.main(["--scene", "no_such_scene", "--ticks", "5", "--no-progress"]) == 2


# Busy processes beside it: its condition is that load, not a second test
# worker's on top (`make test` runs the `loaded` tests alone). The other tests
# tick on the simulated clock: a worker beside them changes only their time.
@pytest.mark.loaded
@pytest.mark.parametrize("load", [2, 4])
def test_realtime_soak_with_busy_processes_beside_it(load):
    """--realtime --load K: ticks on the wall clock with K busy processes on
    the two cores, the arm executing each command until the next one arrives
    (at rest after its validity). Late ticks and deadline answers are
    expected on a loaded machine; a collision is not. At load 4 every tick
    is late (about 15 ms): with commands anchored at their tick's start the
    arm executed the tails of their profiles only and the moving balls
    reached it (docs/safety.md, when the filter is late)."""
    from cbf_filter.tools.load import busy_load
    opt = SoakOptions(ticks=600, samples=SAMPLES, seed=3, substeps=2, progress=False,
                      warmup=100, realtime=True, bad_rate=0.0, load=load,
                      config={"command_validity": 0.015, "tick_budget": 0.6})
    with busy_load(opt.load) as pids:
        assert len(pids) == load
        r = run_soak(opt)
    print(soak.format_report(r))
    rt = r["realtime"]
    assert r["collision_ticks"] == 0, soak.format_report(r)
    assert r["nan_outputs"] == 0 and r["over_limit_outputs"] == 0
    assert rt["validity_s"] == 0.015
    # How many ticks were late depends on the machine (a speed, for a benchmark);
    # what counts as late is test_command.py's fake-clock test of RealTime.wait.
    assert sum(r["paths"].values()) == 600


def test_soak_on_an_arm_with_acceleration_limits():
    """``arm_acceleration``: the lagging arm, the filter told; garbage and
    fallbacks brake (not counted as leaked), every command within a·dt of the
    arm's velocity, no collision. The same arm with the filter not told
    gets commands it cannot execute."""
    opt = dict(ticks=400, samples=SAMPLES, seed=7, progress=False, arm_acceleration="5")
    r = run_soak(SoakOptions(**opt, bad_rate=0.02))
    assert r["ok"] and r["filter_told"] and r["over_acceleration_outputs"] == 0
    assert r["peak_accel"] <= 5.0 * (1 + 1e-9) and r["garbage_injected"] > 0
    assert r["paths"].get("fallback", 0) > 0 and r["garbage_leaked"] == 0
    blind = run_soak(SoakOptions(**opt, filter_limits="none", bad_rate=0.0))
    assert not blind["filter_told"] and blind["peak_accel"] > 10.0
