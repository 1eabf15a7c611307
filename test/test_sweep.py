"""cbf-filter sweep: spec expansion and keys, the results file, the bench's
result per trial, local workers, resume, Ctrl-C and a SIGKILLed worker (real
processes). Trials are kept to 0.2-0.5 s of simulated time (20-50 ticks) of
the UR5 block scene; results are compared on what does not depend on the
machine (success, collision, clearance, ticks, fallbacks), never on time."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from cbf_filter.tools import bench
from cbf_filter.tools.sweep import main_sweep
from cbf_filter.tools.sweep.run import run_sweep, spec_rows
from cbf_filter.tools.sweep.spec import SpecError, key_id, load_spec, parse_spec
from cbf_filter.tools.sweep.store import ResultsFile, read_rows
from cbf_filter.tools.sweep.summary import compare, deterministic, format_table, groups
from freshproc import in_fresh_process

SHORT = {"scenes": ["ur5_block"], "methods": ["sampled_cbf"], "trial": {"time_limit": 0.2}}


def spec_file(tmp_path: Path, name: str = "s", **kw) -> Path:
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump({"name": name, **SHORT, **kw}))
    return p


# --------------------------------------------------------------------------- spec and keys
def test_grid_and_random_expand_to_keyed_trials():
    sw = parse_spec({"scenes": ["ur5_block", "window"], "methods": ["sampled_cbf", "passthrough"],
                     "seeds": [3, 4, 3], "grid": {"kappa": [50, 100.0],
                                                  "follower.velocity_scale": [0.3]},
                     "random": {"count": 2, "seed": 1,
                                "fields": {"margin": {"uniform": [0.001, 0.002]}}}})
    keys = sw.trials()
    assert len(sw.param_sets) == 4 and len(keys) == 2 * 2 * 4 * 2  # seeds deduplicated
    assert len({key_id(k) for k in keys}) == len(keys)
    k = keys[0]
    assert k["params"] == {"follower.velocity_scale": 0.3, "kappa": 50.0}
    assert k["filter"]["kappa"] == 50.0 and k["follower"]["velocity_scale"] == 0.3
    assert k["seed"] == 3 and "seed" not in k["filter"] and k["trial"]["time_limit"] is None
    # the bench's per-scene defaults are part of the key (window: margin 1.5 mm)
    win = [k for k in keys if k["scene"] == "window" and "margin" not in k["params"]]
    assert win and all(k["filter"]["margin"] == 0.0015 for k in win)
    # seeded draws: the same spec gives the same sets; a changed value a new id
    again = parse_spec({"scenes": ["window"], "methods": ["sampled_cbf"], "random": {
        "count": 2, "seed": 1, "fields": {"margin": {"uniform": [0.001, 0.002]}}}})
    assert [p["margin"] for p in again.param_sets] == [p["margin"] for p in sw.param_sets[2:]]
    other = dict(k, filter=dict(k["filter"], kappa=51.0))
    assert key_id(other) != key_id(k) and key_id(dict(k)) == key_id(k)
    # the shipped example specs load, by file or by name
    assert len(load_spec("quick").trials()) == 40
    for p in (Path(__file__).parent.parent / "config" / "sweeps").glob("*.yaml"):
        assert load_spec(p).trials()


@pytest.mark.parametrize("spec, field", [
    ({"scenes": ["nowhere"], "methods": ["sampled_cbf"]}, "scenes"),
    ({"scenes": ["window"], "methods": ["bogus"]}, "methods"),
    ({"scenes": ["window"], "methods": ["sampled_cbf"], "grid": {"kapa": [1.0]}}, "grid.kapa"),
    ({"scenes": ["window"], "methods": ["sampled_cbf"], "grid": {"kappa": ["x"]}}, "grid.kappa"),
    ({"scenes": ["window"], "methods": ["sampled_cbf"], "filter": {"verify_rounds": 1.5}},
     "filter.verify_rounds"),
    ({"scenes": ["window"], "methods": ["sampled_cbf"], "seeds": {"count": 0}}, "seeds"),
    ({"scenes": ["window"], "methods": ["sampled_cbf"], "trial": {"time": 1}}, "trial.time"),
    ({"scenes": ["window"], "methods": ["sampled_cbf"], "random": {"fields": {
        "kappa": {"gauss": [1, 2]}}}}, "random.fields.kappa"),
    ({"scenes": ["window"], "methods": ["sampled_cbf"], "extra": 1}, "extra"),
])
def test_bad_spec_names_file_and_field(spec, field):
    with pytest.raises(SpecError) as e:
        parse_spec(spec, "my.yaml")
    msg = str(e.value)
    assert msg.startswith(f"my.yaml: {field}:") and "\n" not in msg


def test_invalid_filter_value_is_refused_before_running(tmp_path, capsys):
    from cbf_filter.tools.cli import main
    p = spec_file(tmp_path, grid={"risk": [1.5]})
    assert main(["sweep", str(p), "--out", str(tmp_path / "r.jsonl")]) == 2
    assert "risk" in capsys.readouterr().err
    assert not (tmp_path / "r.jsonl").exists() or not read_rows(tmp_path / "r.jsonl")


def test_results_file_survives_a_torn_last_line(tmp_path):
    p = tmp_path / "r.jsonl"
    with ResultsFile(p) as f:
        f.add({"id": "a", "x": float("nan")})
    with open(p, "a") as fh:
        fh.write('{"id": "b", "x"')  # a write cut short by a kill
    assert [r["id"] for r in read_rows(p)] == ["a"]
    assert read_rows(p)[0]["x"] is None  # NaN is not JSON: written as null
    with ResultsFile(p) as f:  # appending cuts the torn tail first
        f.add({"id": "c"})
    assert [json.loads(line)["id"] for line in p.read_text().splitlines()] == ["a", "c"]
    p.write_text('{"id": "a"}\nnot json\n{"id": "c"}\n')
    with pytest.raises(ValueError, match=r"r.jsonl:2"):
        read_rows(p)


# --------------------------------------------------------------------------- same as bench
def test_a_sweep_row_is_the_bench_result_of_that_trial(tmp_path):
    """The sweep's trial (seed 4, kappa 50) against `cbf-filter bench` running
    that one trial alone: the same success, collision, clearance, ticks."""
    sw = load_spec(spec_file(tmp_path, seeds=[4], grid={"kappa": [50.0]}))
    out = tmp_path / "r.jsonl"
    run_sweep(sw, out, progress=False, log=lambda *_: None)
    (row,) = read_rows(out)
    js = tmp_path / "bench.json"
    assert bench.main(["--scene", "ur5_block", "--method", "sampled_cbf", "--trials", "1",
                       "--seed", "4", "--time-limit", "0.2", "--set", "kappa=50",
                       "--json", str(js), "--no-progress"]) == 0
    ref = json.loads(js.read_text())["trials"][0]
    assert deterministic(row) == deterministic({"result": ref})
    assert row["result"]["seed"] == 4 and row["result"]["ticks"] == 20
    assert len(row["ticks_ms"]) == 20
    assert set(ref) == set(row["result"])  # the bench's whole trial record


def quiet_sweep(sw, out, **kw):
    """run_sweep without progress or log lines (module-level: a spawned child runs it)."""
    return run_sweep(sw, out, progress=False, log=lambda *_: None, **kw)


def test_local_workers_give_the_sequential_results_and_resume(tmp_path, capsys):
    sw = load_spec(spec_file(tmp_path, methods=["sampled_cbf", "linearized_sdf"],
                             seeds={"start": 0, "count": 2}))
    seq, par = tmp_path / "seq.jsonl", tmp_path / "par.jsonl"
    a = in_fresh_process(quiet_sweep, sw, seq)  # in-process, but in a fresh process (freshproc)
    b = run_sweep(sw, par, workers=2, progress=False, log=lambda *_: None)
    assert a.ran == b.ran == 4 and not b.stats.pool_restarts
    n, diff = compare(read_rows(seq), read_rows(par))
    assert n == 4 and diff == []
    assert {r["pid"] for r in read_rows(par)} != {os.getpid()}  # really other processes
    assert all(r["under_load"] for r in read_rows(par))
    assert not any(r["under_load"] for r in read_rows(seq))
    # drop two rows: a resumed sweep runs exactly those two
    rows = read_rows(par)
    par.write_text("".join(json.dumps(r) + "\n" for r in rows[:2]))
    c = run_sweep(sw, par, workers=2, progress=False, log=lambda *_: None)
    assert (c.skipped, c.ran) == (2, 2)
    assert sorted(r["id"] for r in read_rows(par)) == sorted(r["id"] for r in rows)
    d = run_sweep(sw, par, progress=False, log=lambda *_: None)
    assert (d.skipped, d.ran) == (4, 0)
    table = format_table(groups(spec_rows(sw, par)))
    assert "| ur5_block | sampled_cbf | (fixed) | 0/2 | 0/2 |" in table
    assert "under load" in table  # parallel tick times are labelled


def test_main_writes_table_and_pareto_plot(tmp_path, capsys):
    p = spec_file(tmp_path, methods=["linearized_sdf", "passthrough"], seeds=[0])
    out = tmp_path / "r.jsonl"
    assert main_sweep([str(p), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "| 1 | ur5_block | linearized_sdf |" in text and "under load" not in text
    assert out.with_suffix(".png").stat().st_size > 0
    assert "| 2 | ur5_block | passthrough |" in out.with_suffix(".md").read_text()
    # --compare: a results file against itself is identical
    assert main_sweep([str(p), "--out", str(out), "--workers", "1", "--no-progress",
                       "--compare", str(out)]) == 0
    assert "2 common trials, identical" in capsys.readouterr().out


# --------------------------------------------------------------------------- real processes
def _deliverable_sigint() -> None:
    """In the child before exec: SIGINT at its default and not blocked, as a
    shell starts a foreground job. Both are inherited, and a pytest-xdist
    worker's children have been seen to ignore the Ctrl-C below."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _sweep_proc(tmp_path: Path, spec: Path, out: Path, *args: str) -> subprocess.Popen:
    log = open(tmp_path / "sweep.log", "w")  # noqa: SIM115
    p = subprocess.Popen([sys.executable, "-m", "cbf_filter.tools.cli", "sweep", str(spec),
                          "--out", str(out), "--no-progress", *args],
                         stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                         start_new_session=True,  # its own process group, as in a terminal
                         preexec_fn=_deliverable_sigint)
    p.logfile = tmp_path / "sweep.log"
    return p


def _wait_rows(out: Path, n: int, p: subprocess.Popen, timeout: float = 240.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end and p.poll() is None:
        if out.exists() and len(read_rows(out)) >= n:
            return
        time.sleep(0.1)
    raise AssertionError(f"no {n} rows in {out}: " + p.logfile.read_text())


def _workers_of(pid: int) -> list[int]:
    """The pool's worker processes: spawned children (not the resource tracker)."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        for c in (task / "children").read_text().split():
            cmd = Path(f"/proc/{c}/cmdline").read_bytes().replace(b"\0", b" ")
            if b"spawn_main" in cmd:
                out.append(int(c))
    return out


def test_sigkilled_worker_its_trial_retried_nothing_lost(tmp_path):
    spec = spec_file(tmp_path, seeds={"start": 0, "count": 8}, trial={"time_limit": 0.5})
    out = tmp_path / "r.jsonl"
    p = _sweep_proc(tmp_path, spec, out, "--workers", "2")
    try:
        _wait_rows(out, 1, p)
        workers = _workers_of(p.pid)
        assert workers, p.logfile.read_text()
        os.kill(workers[0], signal.SIGKILL)  # mid-trial: 7 trials are still to run
        assert p.wait(300) == 0, p.logfile.read_text()
    finally:
        if p.poll() is None:
            p.kill()
    log = p.logfile.read_text()
    rows = read_rows(out)
    ids = [key_id(k) for k in load_spec(spec).trials()]
    assert sorted(r["id"] for r in rows) == sorted(ids)  # each trial once, none lost
    assert not any("error" in r for r in rows)
    assert "a worker died; trial" in log and "worker deaths: 1 (pool restarted)" in log, log
    assert any(r["attempt"] == 2 for r in rows), log  # the retried trial's row says so


@pytest.mark.parametrize("workers", ["1", "2"])
def test_ctrl_c_leaves_a_valid_file_and_resume_runs_only_the_rest(tmp_path, workers):
    spec = spec_file(tmp_path, seeds={"start": 0, "count": 6}, trial={"time_limit": 0.5})
    out = tmp_path / "r.jsonl"
    p = _sweep_proc(tmp_path, spec, out, "--workers", workers)
    try:
        _wait_rows(out, 2, p)
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C: the driver and its workers
        assert p.wait(60) == 130, p.logfile.read_text()
    finally:
        if p.poll() is None:
            p.kill()
    assert "interrupted" in p.logfile.read_text()
    lines = out.read_text().splitlines()
    first = [json.loads(line) for line in lines]  # every line is a whole JSON row
    assert 2 <= len(first) < 6
    p = _sweep_proc(tmp_path, spec, out, "--workers", workers)
    assert p.wait(240) == 0
    log = p.logfile.read_text()
    assert f"{len(first)} already in" in log and f"running {6 - len(first)} " in log, log
    rows = read_rows(out)
    assert len(rows) == 6 and len({r["id"] for r in rows}) == 6
    assert rows[:len(first)] == first  # the old rows untouched


def test_cli_lists_and_dispatches_sweep_and_tune(capsys):
    from cbf_filter.tools.cli import main
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "sweep" in text and "tune" in text
    for cmd in ("sweep", "tune"):
        with pytest.raises(SystemExit) as e:
            main([cmd, "--help"])
        assert e.value.code == 0 and f"cbf-filter {cmd}" in capsys.readouterr().out
    assert main(["sweep", "/nonexistent/spec.yaml"]) == 2
    assert "spec.yaml" in capsys.readouterr().err
