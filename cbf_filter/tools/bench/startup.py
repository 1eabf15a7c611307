"""Node start-up time with and without the URDF facts cache, in the same process.

``python -m cbf_filter.tools.bench.startup --runs 5`` starts ``mock_arm``,
``filter_node`` and ``waypoint_follower`` (the Gen3, scene ``window``) one at a
time on a ROS domain of their own, ``--runs`` times each with the cache off
(``CBF_FILTER_CACHE_DIR=off``: the reference, every start parses with yourdfpy)
and with it warm (a folder of this run's, filled by one start before the timed
ones), alternating so that a drifting machine load falls on both. A start's time
runs from ``Popen`` to the node's first log line that says it is running
(:data:`READY`). It prints, per node, the median and p99 of both and their ratio
(cached / off), and the mean over the nodes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ...core.paths import default_urdf, share_dir
from ..rosprocs import claim_domain, release_domain, stop
from .doc_block import add_write_args, write_measured

#: Each node's log line that says it has its robot and is running.
READY = {'mock_arm': 'joints at', 'filter_node': 'filtering ',
         'waypoint_follower': 'following '}


def start_time(node: str, env: dict, log: Path, timeout: float = 60.0) -> float:
    """Seconds from ``Popen`` to the node's :data:`READY` line (``nan``: none in ``timeout``)."""
    cmd = [sys.executable, '-m', f'cbf_filter.nodes.{node}', '--ros-args', '--params-file',
           str(share_dir() / 'config' / 'gen3_filter.yaml'), '-p', f'urdf_path:={default_urdf()}',
           '-p', 'scene_file:=window']
    with open(log, 'w') as fh:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, env=env, stdin=subprocess.DEVNULL, stdout=fh,
                             stderr=subprocess.STDOUT)
        took = float('nan')
        try:
            while time.perf_counter() - t0 < timeout and p.poll() is None:
                if READY[node] in log.read_text():
                    took = time.perf_counter() - t0
                    break
                time.sleep(0.005)
        finally:
            stop({node: p})
    return took


def measure(runs: int, nodes: tuple[str, ...] = tuple(READY), progress: bool = True) -> dict:
    """``{node: {'off': [s, ...], 'cached': [s, ...]}}``: ``runs`` starts of each."""
    from tqdm import tqdm

    domain = claim_domain()
    out: dict = {n: {'off': [], 'cached': []} for n in nodes}
    with tempfile.TemporaryDirectory(prefix='cbf_filter_startup_') as tmp:
        base = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED='1',
                    ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        envs = {'off': {**base, 'CBF_FILTER_CACHE_DIR': 'off'},
                'cached': {**base, 'CBF_FILTER_CACHE_DIR': str(Path(tmp) / 'cache')}}
        log = Path(tmp) / 'node.log'
        start_time(nodes[0], envs['cached'], log)  # fills the cache (the same URDF for all)
        try:
            steps = [(n, k, mode) for n in nodes for k in range(runs)
                     for mode in (('off', 'cached') if k % 2 == 0 else ('cached', 'off'))]
            for n, _, mode in tqdm(steps, desc='starts', unit='start', disable=not progress,
                                   file=sys.stderr):
                out[n][mode].append(start_time(n, envs[mode], log))
        finally:
            release_domain(domain)
    return out


def report(res: dict) -> str:
    """One line per node: median / p99 of both, ratio cached / off; and the mean ratio."""
    lines = ['node                off median  p99 [s]   cached median  p99 [s]   ratio median  p99']
    ratios = []
    for n, r in res.items():
        off, cached = np.asarray(r['off']), np.asarray(r['cached'])
        m = [float(np.median(off)), float(np.percentile(off, 99)),
             float(np.median(cached)), float(np.percentile(cached, 99))]
        ratios.append(m[2] / m[0])
        lines.append(f'{n:<19} {m[0]:10.2f} {m[1]:6.2f}   {m[2]:13.2f} {m[3]:6.2f}   '
                     f'{m[2] / m[0]:12.2f} {m[3] / m[1]:5.2f}')
    lines.append(f'mean of the median ratios: {np.mean(ratios):.2f}')
    return '\n'.join(lines)


def markdown(res: dict) -> str:
    """:func:`report` as a Markdown table (``--write``)."""
    from .doc_block import markdown_table
    rows = [[n, f"{np.median(r['off']):.2f} / {np.percentile(r['off'], 99):.2f}",
             f"{np.median(r['cached']):.2f} / {np.percentile(r['cached'], 99):.2f}"]
            for n, r in res.items()]
    return markdown_table(['node', 'facts cache off: median / p99 [s]',
                           'cached: median / p99 [s]'], rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m cbf_filter.tools.bench.startup',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=5, help='starts per node and setting (default 5)')
    ap.add_argument('--nodes', default=','.join(READY),
                    help=f'comma-separated, of {", ".join(READY)} (default all)')
    add_write_args(ap, 'node start-up')
    a = ap.parse_args(argv)
    nodes = tuple(n for n in a.nodes.split(',') if n)
    bad = [n for n in nodes if n not in READY]
    if bad or a.runs < 1:
        ap.error(f"--nodes: '{bad[0]}' is not one of {', '.join(READY)}" if bad
                 else '--runs must be at least 1')
    res = measure(a.runs, nodes)
    if any(np.isnan(v).any() for r in res.values() for v in r.values()):
        print('a node did not report running within 60 s (its log: the last start only)',
              file=sys.stderr)
        return 1
    print(report(res))
    if a.write:
        write_measured(Path(a.write), a.block, markdown(res),
                       'python -m cbf_filter.tools.bench.startup', list(argv or sys.argv[1:]))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
