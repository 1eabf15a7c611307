"""How long a node started beside a running one takes to be heard, with and without
``config/fastdds_local.xml``, in the same process.

``python -m cbf_filter.tools.bench.discovery --runs 10`` runs, ``--runs`` times for
each setting and alternating: a fresh interpreter (so that Fast DDS reads its
profile anew) creates a listener node on a free ROS domain, then starts
``mock_arm`` and reports the seconds from the arm's "running" log line (that of
:data:`.startup.READY`) to the listener's first ``joint_states``. ``default``:
Fast DDS's own participant defaults (announcements every 3 s; the reference);
``local``: the profile of :func:`cbf_filter.core.paths.local_discovery_profile`,
for both processes. It prints the median and p99 of both, their ratio
(local / default) and how many waits were over 1 s. Discovery is kept on this
host (``LOCALHOST``) either way.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from ...core.paths import FASTDDS_PROFILE_VARIABLES, local_discovery_profile
from .doc_block import add_write_args, write_measured

#: The fresh interpreter's work: listener, arm, the wait (printed as JSON).
_PROBE = r'''
import json, os, re, subprocess, sys, tempfile, time
import rclpy
from sensor_msgs.msg import JointState
from cbf_filter.core.paths import default_urdf, share_dir
from cbf_filter.tools.bench.startup import READY
from cbf_filter.tools.rosprocs import stop
ctx = rclpy.Context()
rclpy.init(context=ctx)
node = rclpy.create_node('discovery_probe', context=ctx)
heard = []
node.create_subscription(JointState, '/joint_states',
                         lambda m: heard or heard.append(time.time()), 10)
ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
ex.add_node(node)
log = tempfile.NamedTemporaryFile('w+', suffix='.log', delete=False)
arm = subprocess.Popen([sys.executable, '-m', 'cbf_filter.nodes.mock_arm', '--ros-args',
                        '--params-file', str(share_dir() / 'config' / 'gen3_filter.yaml'),
                        '-p', f'urdf_path:={default_urdf()}', '-p', 'scene_file:=window'],
                       stdout=log, stderr=subprocess.STDOUT)
t0 = time.time()
while not heard and time.time() - t0 < 30.0:
    ex.spin_once(timeout_sec=0.01)
stop({'mock_arm': arm}, timeout=10.0)
m = re.search(r'\[(\d+\.\d+)\] \[mock_arm\]: .*' + re.escape(READY['mock_arm']),
              open(log.name).read())
os.unlink(log.name)
print(json.dumps(heard[0] - float(m.group(1)) if heard and m else None))
'''


def wait_once(profile: bool) -> float:
    """One fresh probe: seconds from the arm running to the listener hearing it
    (``nan``: not within 30 s)."""
    from ..rosprocs import claim_domain, release_domain

    domain = claim_domain()
    env = {k: v for k, v in os.environ.items() if k not in FASTDDS_PROFILE_VARIABLES}
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    if profile:
        env.update(local_discovery_profile({}))
    try:
        out = subprocess.run([sys.executable, '-c', _PROBE], env=env, capture_output=True,
                             text=True, timeout=90).stdout.strip().splitlines()
    finally:
        release_domain(domain)
    value = json.loads(out[-1]) if out else None
    return float('nan') if value is None else float(value)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='python -m cbf_filter.tools.bench.discovery',
                                 description=__doc__.splitlines()[0])
    ap.add_argument('--runs', type=int, default=10, help='probes per setting (default 10)')
    add_write_args(ap, 'discovery')
    a = ap.parse_args(argv)
    if a.runs < 1:
        ap.error('--runs must be at least 1')
    from tqdm import tqdm

    res: dict[str, list[float]] = {'default': [], 'local': []}
    order = [m for k in range(a.runs) for m in (('default', 'local') if k % 2 == 0
                                                  else ('local', 'default'))]
    for mode in tqdm(order, desc='probes', unit='probe', file=sys.stderr):
        res[mode].append(wait_once(mode == 'local'))
    if any(np.isnan(v).any() for v in res.values()):
        print('a listener did not hear the arm within 30 s', file=sys.stderr)
        return 1
    print('setting   median [s]  p99 [s]  waits over 1 s')
    for mode, w in res.items():
        v = np.asarray(w)
        print(f'{mode:<8} {np.median(v):11.3f} {np.percentile(v, 99):8.3f}  '
              f'{int(np.sum(v > 1.0))} of {v.size}')
    d, lo = np.asarray(res['default']), np.asarray(res['local'])
    print(f'ratio local / default: median {np.median(lo) / np.median(d):.3f}, '
          f'p99 {np.percentile(lo, 99) / np.percentile(d, 99):.3f}')
    if a.write:
        write_measured(Path(a.write), a.block, markdown(res),
                       'python -m cbf_filter.tools.bench.discovery', list(argv or sys.argv[1:]))
    return 0


def markdown(res: dict[str, list[float]]) -> str:
    """The waits per setting as a Markdown table (``--write``)."""
    from .doc_block import markdown_table
    names = {'default': 'Fast DDS default (announcements every 3 s)',
             'local': '`fastdds_local.xml` (every 0.25 s)'}
    rows = [[names[m], f'{np.median(w):.3f}', f'{np.percentile(w, 99):.3f}',
             f'{int(np.sum(np.asarray(w) > 1.0))} of {len(w)}'] for m, w in res.items()]
    return markdown_table(['discovery setting', 'median [s]', 'p99 [s]', 'waits over 1 s'], rows)


if __name__ == '__main__':
    raise SystemExit(main())
