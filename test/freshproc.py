"""Run a call in a new interpreter (``spawn``), for tests that compare an
in-process result with worker processes' results bit for bit.

Why: a trial's float results depend on what the process computed before.
After another robot's obstacle-pair distance queries (test_deadline's gen3 in
the window scene) the UR5 models *built afterwards* give signed distances
that differ by ~5e-12 m from a fresh process's (models built before are not
affected; pure-Python state, numpy/BLAS, the FP environment and the hulls'
vertices are unchanged: the state is native, inside coal/pinocchio). The
sweep's workers are fresh spawned processes, so the reference they are
compared with must come from a fresh process too, whatever ran earlier in
the pytest process. The comparison itself stays exact.
"""
from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable


def in_fresh_process(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)`` run in a spawned interpreter; its return value.

    ``fn`` and the arguments must be picklable (module-level functions; the
    test directory is on the child's ``sys.path`` as on the parent's)."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args, **kwargs).result()
