"""The filter configuration each paper scene is benchmarked with (one table:
bench, its paired and variant runs, the sweep, the demo and the tests read it)."""

#: FilterConfig changes a scene needs (the scene YAML has no filter section),
#: the same for every method.
#: shelf_*: the slot leaves 1.4 mm per side, below the default 3 mm margin.
#: window*: the window leaves 4.2 mm per side and the trials shift the board
#: by up to 5 mm; a 3 mm margin leaves ±1.2 mm of play, and trials whose
#: shift puts the planned in-window waypoint at 0–1.5 mm deadlock at the
#: window's edge (measured: seeds 4, 15 and 19 of 20). 1.5 mm keeps 2.7 mm.
SCENE_FILTER_DEFAULTS = {
    "window": {"margin": 0.0015},
    "window_moving": {"margin": 0.0015},
    "shelf_left": {"margin": 0.0005},
    "shelf_right": {"margin": 0.0005},
}
