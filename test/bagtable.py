"""Helpers for the bag tests: read the topic table that ``cbf-filter record``,
``replay`` and ``bag-info`` print; the one-ball scene of the offline bags."""
import re

_ROW = re.compile(r'^\s+(/\S+)\s+(\(not published\)|\S+)\s+(\d+)(?:\s+\S+ Hz)?\s*$')


def topic_counts(stdout: str) -> dict[str, int]:
    """topic -> message count from a printed topic table."""
    out = {}
    for ln in stdout.splitlines():
        m = _ROW.match(ln)
        if m:
            out[m.group(1)] = int(m.group(3))
    return out


JOINTS = [f'joint_{i}' for i in range(1, 8)]
#: The offline refilter bags' scene: the Gen3 moving past one ball.
BALL_SCENE = {
    'name': 'bag_test_ball', 'frame': 'base_link', 'joints': JOINTS,
    'start': [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57],
    'waypoints': [[0.9, 0.6, 3.14, -1.8, 0.0, 0.96, 1.57]],
    'obstacles': [{'name': 'ball', 'shape': 'sphere', 'radius': 0.05,
                   'position': [0.4312, -0.2061, 0.4291]}],
}
