"""Where the trials run: this process, local worker processes, or Ray.

Every engine takes trial keys and calls ``on_row(row)`` in the driver as
each trial finishes (the driver appends it to the results file at once).
Scheduling and transport are the engines' own: a
``concurrent.futures.ProcessPoolExecutor`` for local workers, Ray tasks for
a cluster; nothing here is a scheduler of its own.

Worker death. A local worker that dies (SIGKILL, out of memory) breaks the
whole pool: every unfinished future fails with ``BrokenProcessPool`` and the
executor cannot tell which trial killed it. The local engine then starts a
new pool and resubmits the unfinished keys; the keys that were in flight when
it broke (the futures the pool had marked running) are counted as retried,
and a key in flight at ``max_retries + 1`` breaks is given up (an error row)
so that one trial that always kills its worker cannot loop forever. Ray
retries a task whose worker died by itself (``max_retries``).
"""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import Callable

from .spec import key_id
from .trial import run_key

OnRow = Callable[[dict], None]


@dataclass
class RunStats:
    """What an engine reports besides the rows."""

    retried: dict[str, int] = field(default_factory=dict)  # key id -> times resubmitted
    pool_restarts: int = 0
    given_up: list[str] = field(default_factory=list)

    @property
    def retries(self) -> int:
        return sum(self.retried.values())


def default_workers() -> int:
    """All cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


def run_inline(keys: list[dict], on_row: OnRow) -> RunStats:
    """Sequentially in this process (``--workers 1``): the bench's way."""
    for k in keys:
        on_row(run_key(k))
    return RunStats()


def _error_row(key: dict, why: str) -> dict:
    return {"id": key_id(key), "key": key, "error": why}


def _submit_all(pool: ProcessPoolExecutor, pending: dict[str, dict]) -> dict:
    return {pool.submit(run_key, k): kid for kid, k in pending.items()}


def run_local(keys: list[dict], on_row: OnRow, workers: int, max_retries: int = 2,
              on_retry: Callable[[str, int], None] | None = None) -> RunStats:
    """``workers`` local processes (spawned: no state forked from the driver).

    Args:
        keys: trial keys to run.
        on_row: called in the driver with each finished row.
        workers: pool size.
        max_retries: resubmissions of a trial in flight when its pool broke.
        on_retry: called with (key id, attempt) when such a trial is resubmitted.
    Returns:
        :class:`RunStats` with the retried trials and pool restarts."""
    stats = RunStats()
    pending = {key_id(k): k for k in keys}
    ctx = multiprocessing.get_context("spawn")
    while pending:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        futs = _submit_all(pool, pending)
        in_flight: set[str] = set()  # ever handed to a worker by this pool, not finished
        broken = False
        try:
            while futs and not broken:
                # The executor marks a future running when it hands it to its
                # call queue; polling keeps every such key, since after a break
                # all futures look alike (finished with BrokenProcessPool).
                in_flight |= {futs[f] for f in futs if f.running()}
                done, _ = wait(futs, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                for f in done:
                    kid = futs.pop(f)
                    try:
                        row = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    pending.pop(kid)
                    in_flight.discard(kid)
                    row["attempt"] = stats.retried.get(kid, 0) + 1
                    on_row(row)
            if broken:
                stats.pool_restarts += 1
                _count_retries(stats, pending, in_flight, max_retries, on_row, on_retry)
        finally:
            pool.shutdown(wait=not broken, cancel_futures=True)
    return stats


#: s between looks at which futures the pool has handed to its workers
_POLL_S = 0.05


def _count_retries(stats: RunStats, pending: dict[str, dict], in_flight: set[str],
                   max_retries: int, on_row: OnRow,
                   on_retry: Callable[[str, int], None] | None) -> None:
    """After a broken pool: count the in-flight trials as retried, give up
    those retried too often (an error row each)."""
    for kid in sorted(in_flight & set(pending)):
        n = stats.retried.get(kid, 0) + 1
        if n > max_retries:
            stats.given_up.append(kid)
            on_row(_error_row(pending.pop(kid), f"worker died {n} times running this trial"))
            continue
        stats.retried[kid] = n
        if on_retry is not None:
            on_retry(kid, n + 1)


def run_ray(keys: list[dict], on_row: OnRow, workers: int, address: str | None = None,
            max_retries: int = 2) -> RunStats:
    """Ray tasks: on the cluster at ``address``, else on a local Ray instance
    of ``workers`` CPUs. One task per trial (1 CPU each); Ray reruns a task
    whose worker died up to ``max_retries`` times."""
    try:
        import ray
    except ModuleNotFoundError:
        raise ValueError("--engine ray needs Ray: pip install -r requirements-ray.txt "
                         "(or pip install .[ray])") from None
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            # A small local instance: no dashboard, a modest object store
            # (rows are a few kB), the workers' output not mirrored here.
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False,
                     object_store_memory=100 * 1024 * 1024)
    try:
        task = ray.remote(num_cpus=1, max_retries=max_retries)(run_key)
        refs = {task.remote(k): key_id(k) for k in keys}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1)
            for ref in done:
                refs.pop(ref)
                row = ray.get(ref)
                row["attempt"] = 1  # Ray's own reruns are not visible to the driver
                on_row(row)
    except KeyboardInterrupt:
        for ref in refs:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
    return RunStats()
