"""One sweep trial from its key: the benchmark's own trial.

:func:`run_key` rebuilds the objects ``cbf-filter bench`` builds
(:func:`..bench.runner.bench_world`: scene, filter robot, ground-truth robot)
and calls the bench's :func:`..bench.runner.run_trial` with the same seed and
keyword arguments, so a row of a sweep is the bench's result for that trial.
Loading a robot takes seconds; a worker process keeps the worlds it has
loaded (keyed by scene and robot files), since a sweep sends it many trials
of the same scene.
"""

from __future__ import annotations

import os
import socket
import time

from cbf_filter.core.filter.safety_filter import FilterConfig

from ..bench.runner import BenchRobot, TrialOptions, bench_world, run_trial
from .spec import follower_config, key_id

#: worlds loaded by this process: (scene, scene digest, robot options) -> (scene, robot, truth)
_WORLDS: dict[tuple, tuple] = {}

def filter_config(key: dict) -> FilterConfig:
    """The FilterConfig of a key (its seed is set per trial by run_trial)."""
    return FilterConfig(**key["filter"]).validate()


def _world(key: dict, cfg: FilterConfig) -> tuple:
    r = key["robot"]
    wkey = (key["scene"], key["scene_sha"], r["urdf"], r["srdf"], tuple(r["package_path"]),
            r["collision_geometry"])
    if wkey not in _WORLDS:
        spec = BenchRobot(r["urdf"], tuple(r["package_path"]), r["srdf"],
                          r["collision_geometry"])
        scene, robot, truth, _load_s = bench_world(key["scene"], cfg, spec)
        _WORLDS[wkey] = (scene, robot, truth)
    return _WORLDS[wkey]


def run_key(key: dict) -> dict:
    """Run one trial; the result row (without the engine's bookkeeping).

    Returns:
        ``{"id", "key", "result", "ticks_ms", "wall_s", "cpu_s", "pid", "host"}``:
        ``result`` is ``TrialResult.to_json()`` exactly as the bench's JSON
        has it, ``ticks_ms`` every tick's filter time (ms, rounded to 1 µs)
        for the pooled tick figures of a summary; ``cpu_s`` the CPU time the
        trial got (with ``wall_s``: how much of a core it had)."""
    kid = key_id(key)
    t0, c0 = time.perf_counter(), time.process_time()
    cfg = filter_config(key)
    scene, robot, truth = _world(key, cfg)
    tr = key["trial"]
    options = TrialOptions(tr["start_perturbation"], tr["obstacle_perturbation"],
                           tr["check_rate"], tr["time_limit"], keep_trace=False)
    res, ticks = run_trial(robot, scene, cfg, key["seed"], follower_config(key["follower"]),
                           options, truth_robot=truth)
    return {"id": kid, "key": key, "result": res.to_json(),
            "ticks_ms": [round(t, 3) for t in ticks], "wall_s": time.perf_counter() - t0,
            "cpu_s": time.process_time() - c0,
            "pid": os.getpid(), "host": socket.gethostname()}
