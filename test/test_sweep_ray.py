"""The Ray engine on a local Ray instance (requirements-ray.txt): the same
per-trial results as the sequential run. Kept to four 0.2 s trials: a local
Ray instance takes a while to start on two cores."""

import pytest
import yaml

from cbf_filter.tools.sweep.run import run_sweep
from cbf_filter.tools.sweep.spec import load_spec
from cbf_filter.tools.sweep.store import read_rows
from cbf_filter.tools.sweep.summary import compare
from freshproc import in_fresh_process
from test_sweep import quiet_sweep


@pytest.mark.alone  # Ray gives its raylet a fixed 30 s to register: not met beside a second worker
def test_ray_gives_the_local_results(tmp_path):
    try:
        import ray  # noqa: F401
    except ModuleNotFoundError:  # make venv installs it: a missing Ray is a broken venv
        pytest.fail("Ray is not installed: make venv installs requirements-ray.txt")
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump({
        "name": "ray", "scenes": ["ur5_block"], "methods": ["sampled_cbf", "linearized_sdf"],
        "seeds": [0, 1], "trial": {"time_limit": 0.2}}))
    sw = load_spec(spec)
    seq, ray_out = tmp_path / "seq.jsonl", tmp_path / "ray.jsonl"
    in_fresh_process(quiet_sweep, sw, seq)  # the sequential reference from a fresh process
    r = run_sweep(sw, ray_out, engine="ray", workers=2, progress=False, log=lambda *_: None)
    assert r.ran == 4 and not r.interrupted
    rows = read_rows(ray_out)
    assert all(x["engine"] == "ray" and x["under_load"] for x in rows)
    n, diff = compare(read_rows(seq), rows)
    assert n == 4 and diff == []
