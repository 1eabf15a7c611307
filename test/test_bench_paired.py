"""cbf_filter.tools.bench.paired: the reference core imported beside this one, ticks replayed on both."""
import subprocess
import sys
from pathlib import Path

import numpy as np

from cbf_filter.core.paths import scene_path
from cbf_filter.core.scene import load_scene
from cbf_filter.tools.bench import SCENE_FILTER_DEFAULTS
from cbf_filter.tools.bench.paired import export_core, make_filter, replay

ROOT = Path(__file__).resolve().parent.parent


def test_reference_core_replays_the_same_ticks(tmp_path):
    """HEAD's core exported under another name is a separate package whose
    filter gives this tree's commands bit for bit on the same ticks (the tree
    under test is HEAD plus at most uncommitted edits, so a difference would
    show up as differing ticks, not as an error); and the comparison is not
    blind: the same reference core with another margin differs on the same ticks."""
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True, check=True).stdout.strip()
    name = export_core(head, ROOT, tmp_path, "paired_ref_test")
    sys.path.insert(0, str(tmp_path))
    try:
        kw = dict(SCENE_FILTER_DEFAULTS.get("window", {}))
        kw["method"] = "sampled_cbf"
        filters = {"ref": [make_filter(name, "window", kw)],  # (one trial, seed 0)
                   "current": [make_filter("cbf_filter.core", "window", kw)]}
        assert type(filters["ref"][0]).__module__ == name + ".safety_filter"
        sc = load_scene(scene_path("window"))
        q0 = np.array(sc.waypoints[2], float)
        ticks = [(q0 + 0.002 * k, np.full(len(q0), 0.2), 0.01 * k, np.zeros(len(q0)), 0)
                 for k in range(4)]
        best, differing = replay(ticks, filters, reps=2)
        other = {"ref": [make_filter(name, "window", dict(kw, margin=kw.get("margin", 0.003)
                                                          + 0.02))],
                 "current": [make_filter("cbf_filter.core", "window", kw)]}
        _, differing_other = replay(ticks, other, reps=1)
    finally:
        sys.path.remove(str(tmp_path))
    assert differing == 0
    assert differing_other > 0
    assert len(best["ref"]) == len(best["current"]) == 4
    assert all(t > 0 for t in best["ref"] + best["current"])


def test_replay_filter_has_the_trials_world():
    """The replay's filter for trial ``seed`` sees that trial's perturbed
    obstacles and seed (where the ticks were recorded), not the scene file's."""
    from cbf_filter.tools.bench.runner import trial_world

    kw = dict(SCENE_FILTER_DEFAULTS.get("window", {}))
    kw["method"] = "sampled_cbf"
    f = make_filter("cbf_filter.core", "window", kw, seed=3)
    world = trial_world(f.robot, load_scene(scene_path("window")), 3)[1]
    plain = load_scene(scene_path("window"))
    got = [o.to_dict()["position"] for o in f.scene.obstacles]
    assert got == [o.to_dict()["position"] for o in world.obstacles]
    assert got != [o.to_dict()["position"] for o in plain.obstacles]
    assert f.config.seed == 3
