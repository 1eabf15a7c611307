"""``cbf-filter bench-table``: the README's results table from bench JSON files
(here synthetic ones: no trial is run)."""
import json

import pytest

from cbf_filter.tools import cli
from cbf_filter.tools.bench import table

MEASURED = {"commit": "abc1234", "date": "2026-01-02 03:04 UTC", "machine": "Test CPU, 2 cores",
            "load": 0.3}


def _run(scene, method, outcomes, replan=False, robot="gen3", margin=0.0015, clear=0.00135,
         median=0.55, p99=11.8, measured=MEASURED):
    """A bench run: ``outcomes`` one of 'ok' (goal), 'stall', 'hit' (collided) per trial."""
    trials = [{"seed": i, "success": o == "ok", "collided": o == "hit"}
              for i, o in enumerate(outcomes)]
    run = {"scene": scene, "method": method, "robot_name": robot, "config": {"margin": margin},
           "follower": {"replan": replan}, "trials": trials,
           "summary": {"min_clearance_m": clear, "tick_ms_median": median, "tick_ms_p99": p99}}
    if measured:
        run["measured"] = measured
    return run


@pytest.fixture
def files(tmp_path):
    plain = [_run("window", "sampled_cbf", ["ok"] * 19 + ["stall"]),
             _run("window", "linearized_sdf", ["ok"] * 18 + ["stall"] * 2),
             _run("window", "passthrough", ["hit"] * 17 + ["ok"] * 3)]
    replan = [_run("window", "sampled_cbf", ["ok"] * 20, replan=True),
              _run("window", "passthrough", ["hit"] * 20, replan=True),  # not counted again
              _run("window", "linearized_sdf", ["ok"] * 19 + ["hit"], replan=True)]
    robots = [_run("panda_block", "sampled_cbf", ["ok"] * 4, robot="panda", margin=0.003,
                   clear=0.00227, median=0.18, p99=8.5, measured=None)]
    out = []
    for name, runs in (("window.json", plain), ("window_replan.json", replan),
                       ("robots.json", robots)):
        (tmp_path / name).write_text(json.dumps(runs if len(runs) > 1 else runs[0]))
        out.append(tmp_path / name)
    return out


def test_rows_count_each_method_and_follower(files):
    rows = table.rows([r for _, r in table.load_runs(files)])
    assert rows == [
        ["Gen3", "`window`", "19/20 / 20/20", "18/20 / 19/20", "17/20", "1",
         "1.35 mm (margin 1.5)", "0.55 / 11.8 ms"],
        ["Panda", "`panda_block`", "4/4 / –", "– / –", "–", "0", "2.27 mm (margin 3)",
         "0.18 / 8.5 ms"]]


def test_write_replaces_the_block_and_stamps_where_the_figures_come_from(files, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\n<!-- BEGIN measured: results -->\nold table\n"
                      "<!-- END measured -->\n\nafter\n")
    assert cli.main(["bench-table", *map(str, files), "--write", str(readme)]) == 0
    text = readme.read_text()
    assert "old table" not in text and text.endswith("<!-- END measured -->\n\nafter\n")
    body = text.split("<!-- BEGIN measured: results -->\n")[1].split("<!-- END measured -->")[0]
    assert body.startswith("| robot | scene |") and "| Gen3 | `window` | 19/20 / 20/20 |" in body
    stamp = body.strip().splitlines()[-1]
    assert stamp.startswith("`cbf-filter bench-table ")
    # files of one commit and machine together; "--write" not in the command to rerun
    assert ("`window.json`, `window_replan.json` at `abc1234`, 2026-01-02 03:04 UTC, Test CPU, "
            "2 cores, load average 0.3") in stamp
    assert "`robots.json`: commit, date and machine not recorded" in stamp
    assert "--write" not in stamp


def test_sources_give_the_span_of_dates_and_loads():
    a = {"commit": "abc1234", "machine": "CPU, 2 cores", "date": "2026-01-02 03:04 UTC",
         "load": 0.3}
    b = dict(a, date="2026-01-02 04:00 UTC", load=2.5)
    runs = [(table.Path("x.json"), {"measured": a}), (table.Path("y.json"), {"measured": b}),
            (table.Path("z.json"), {"measured": dict(a, commit="def5678")})]
    assert table.sources(runs) == (
        "`x.json`, `y.json` at `abc1234`, 2026-01-02 03:04 UTC–2026-01-02 04:00 UTC, CPU, "
        "2 cores, load average 0.3–2.5; `z.json` at `def5678`, 2026-01-02 03:04 UTC, CPU, "
        "2 cores, load average 0.3")


def test_a_file_that_is_not_a_bench_json_is_refused(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"scene": "window"}))
    assert cli.main(["bench-table", str(bad)]) == 2
    assert "bad.json: not a JSON of cbf-filter bench" in capsys.readouterr().err


def test_detail_has_a_row_per_scene_filter_and_follower(files, tmp_path):
    runs = [r for _, r in table.load_runs(files)]
    for r in runs:  # what bench writes per trial beyond _run's
        for t in r["trials"]:
            t.update(ticks=100, fast_path_share=0.5 if r["method"] == "sampled_cbf" else 0.0,
                     time_to_goal_s=15.0 + t["seed"] if t["success"] else None,
                     replans=1 if t["seed"] == 0 else 0)
    body, line = table.detail(runs)
    assert body[0] == ["`window`", "sampled_cbf", "IV-B", "19/20", "0/20", "1", "1.35",
                       "0.55 / 11.8", "50 %", "24.0", "19", "—"]
    assert body[1][:6] == ["`window`", "linearized_sdf", "IV-B", "18/20", "0/20", "2"]
    assert body[1][10] == "18, 19"
    # the replanning follower after the plain one; the collided trial is not a stall
    assert body[3][:6] == ["`window`", "linearized_sdf", "replan", "19/20", "1/20", "0"]
    assert body[2][11] == "1" and body[2][10] == "—"
    assert [r[0] for r in body] == ["`window`"] * 4 + ["`panda_block`"]
    assert line.startswith("`passthrough` collided in `window` 17/20")
    out = tmp_path / "bench.md"
    out.write_text("<!-- BEGIN measured: gen3 scenes -->\nold\n<!-- END measured -->\n")
    assert cli.main(["bench-table", "--detail", *map(str, files), "--write", str(out)]) == 0
    text = out.read_text()
    assert "| scene | method | follower |" in text and "old" not in text
    assert "`passthrough` collided in `window` 17/20" in text


def test_the_timing_table_keeps_the_rows_at_one_tolerance():
    from cbf_filter.tools.bench import timing
    row = dict(structure="aligned", samples=368, risk=0.2, construction_ms_median=2.84,
               cvxpy_ms_median=468.3, ratio=164.8, cvxpy_vectorised_ms_median=15.5,
               ratio_vectorised=5.4, paper_ms=22.3)
    res = {"tick_ms": {}, "rows": [dict(row, tolerance=1e-5), dict(row, tolerance=1e-9, samples=999),
                    dict(row, tolerance=1e-5, samples=50, risk=None, paper_ms=None)]}
    lines = timing.markdown(res).splitlines()
    assert lines[0].startswith("| H | N | risk | tolerance | builder median (ms) |")
    assert lines[2] == "| aligned | 368 | 0.2 | 1e-05 | 2.84 | 468.3 | 164.8 | 15.5 | 5.4 | 22.3 |"
    assert len(lines) == 4 and "| 50 | 0 |" in lines[3]
    assert lines[3].endswith("| – |")
