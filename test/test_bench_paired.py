"""cbf_filter.tools.bench.paired: the reference core imported beside this one, ticks replayed on both."""
import subprocess
import sys
from pathlib import Path

import numpy as np

from cbf_filter.core.paths import scene_path
from cbf_filter.core.obstacles.scene import load_scene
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
        assert type(filters["ref"][0]).__module__ == name + ".filter.safety_filter"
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


def test_variants_count_builds_and_solves_and_name_bad_settings():
    """bench.variants: a setting reaches the filter's builder (or method), the
    defaults replayed twice give the same commands, each build counts at least
    one solve, and a name that is no setting stops with a message."""
    import pytest

    from cbf_filter.tools.bench.variants import apply_variant, replay_variants

    kw = dict(SCENE_FILTER_DEFAULTS.get("window", {}))
    kw["method"] = "sampled_cbf"
    from cbf_filter.core.methods.construction import ConstructionConfig

    filters = {v: [make_filter("cbf_filter.core", "window", kw)] for v in ("", "x", "slot_step=3")}
    apply_variant(filters["slot_step=3"][0], "slot_step=3,prune_first_round=false")
    b = filters["slot_step=3"][0].method.builder
    assert b.cfg.slot_step == 3 and b.prune_first_round is False
    assert filters[""][0].method.builder.cfg.slot_step == ConstructionConfig().slot_step != 3
    sc = load_scene(scene_path("window"))
    q0 = np.array(sc.waypoints[2], float)
    ticks = [(q0 + 0.002 * k, np.full(len(q0), 0.2), 0.01 * k, np.zeros(len(q0)), 0)
             for k in range(4)]
    out = replay_variants(ticks, filters, reps=1)
    assert out["x"]["differ"] == 0 and out["x"]["max_diff"] == 0.0
    built = [r for r in out.values() if r["builds_per_tick"] > 0]
    assert built and all(r["solves_per_build"] >= 1.0 for r in built)
    with pytest.raises(SystemExit, match="no_such"):
        apply_variant(filters["x"][0], "no_such=1")


def test_doc_block_replaces_only_its_block_and_stamps_the_commit(tmp_path):
    """doc_block.write_block: a named block's body is replaced, the text
    around it and other blocks are kept, a missing block is appended; the
    stamp names the command and this checkout's commit."""
    from cbf_filter.tools.bench.doc_block import markdown_table, stamp, write_block

    doc = tmp_path / "doc.md"
    doc.write_text("intro\n<!-- BEGIN measured: a -->\nold a\n<!-- END measured -->\nmiddle\n"
                   "<!-- BEGIN measured: b -->\nold b\n<!-- END measured -->\nend\n")
    write_block(doc, "a", markdown_table(["x", "y"], [["1", "2"]]))
    write_block(doc, "c", "new c")
    text = doc.read_text()
    assert "old a" not in text and "| 1 | 2 |" in text and "old b" in text
    assert text.index("intro") < text.index("| 1 | 2 |") < text.index("middle") < text.index("old b")
    assert text.rstrip().endswith("<!-- BEGIN measured: c -->\nnew c\n<!-- END measured -->")
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=True).stdout.strip()
    line = stamp(ROOT, "cmd --x")
    assert "`cmd --x`" in line and head in line and "cores" in line
