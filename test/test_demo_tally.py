"""``demo --runs R --write FILE.md``: the tally of several runs as a measured
block (here from made-up results: no demo is run)."""
from cbf_filter.tools import cli
from cbf_filter.tools.demo import DemoResult
from cbf_filter.tools.demo_tally import HEADER, tally, tally_row, write_tally


def _results():
    a = DemoResult("window", "sampled_cbf", goal_reached=True, min_clearance_mm=2.4,
                   tick_p99_ms=19.2, deadlines=10, overruns=3, ticks=2000)
    b = DemoResult("window", "sampled_cbf", goal_reached=False, min_clearance_mm=0.9,
                   tick_p99_ms=35.3, deadlines=5, overruns=0, ticks=1500,
                   error="unclean shutdown: recorder killed")
    return [a, b]


def test_the_row_adds_up_the_runs_as_the_line_does():
    rs = _results()
    row = tally_row(rs, 2, "trajectory")
    assert len(row) == len(HEADER)
    assert row == ["2", "trajectory", "2", "0", "1", "0.90", "35.3", "15", "3", "3500",
                   "1 (unclean shutdown: recorder killed)"]
    line = tally(rs, 2, "trajectory")
    assert "0 collisions, 1 reached the goal, min true clearance 0.90 mm" in line
    assert line.endswith("runs with an error 1 (unclean shutdown: recorder killed)")
    assert tally_row(rs[:1], 2, "trajectory")[-1] == "0"


def test_write_puts_the_table_into_the_block_with_the_command(tmp_path):
    page = tmp_path / "b.md"
    page.write_text("x\n<!-- BEGIN measured: under load -->\nold\n<!-- END measured -->\n")
    write_tally(str(page), "under load", _results(), 2, "trajectory",
                ["--runs", "2", "--load", "2", "--write", str(page), "--block", "under load"])
    text = page.read_text()
    assert "old" not in text and "| 2 | trajectory | 2 | 0 | 1 | 0.90 |" in text
    assert "`cbf-filter demo --runs 2 --load 2` at `" in text


def test_the_cli_takes_write_and_block_for_the_demo():
    parser = cli.build_parser()
    args = parser.parse_args(["demo", "--runs", "3", "--write", "x.md", "--block", "b"])
    assert (args.write, args.block, args.runs) == ("x.md", "b", 3)
