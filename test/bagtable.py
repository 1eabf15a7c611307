"""Helpers for the bag tests: read the topic table that ``cbf-filter record``,
``replay`` and ``bag-info`` print and the figures ``refilter`` prints; read a
bag's messages with mcap-ros2-support's reader; the one-ball scene of the
offline bags."""
import re
import warnings

_ROW = re.compile(r'^\s+(/\S+)\s+(\(not published\)|\S+)\s+(\d+)(?:\s+\S+ Hz)?\s*$')


def topic_counts(stdout: str) -> dict[str, int]:
    """topic -> message count from a printed topic table."""
    out = {}
    for ln in stdout.splitlines():
        m = _ROW.match(ln)
        if m:
            out[m.group(1)] = int(m.group(3))
    return out


def refilter_figures(stdout: str) -> dict:
    """What ``refilter`` printed: ticks compared, max and mean |diff|, ticks
    beyond the tolerance, and what was not compared (None when not printed)."""
    m = re.search(r'not compared: (.*)', stdout)
    return {'compared': int(re.search(r'ticks compared:\s+(\d+)', stdout).group(1)),
            'max': float(re.search(r'max \|diff\|:\s+(\S+) rad/s', stdout).group(1)),
            'mean': float(re.search(r'mean \|diff\|:\s+(\S+) rad/s', stdout).group(1)),
            'beyond': int(re.search(r'beyond tolerance: (\d+) of', stdout).group(1)),
            'uncompared': m.group(1) if m else None}


def read_ros2_messages(path, topics=None):
    """mcap-ros2-support's own reader (0.6 flags its module as deprecated in
    favour of make_reader + DecoderFactory, the same decoder)."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', DeprecationWarning)
        from mcap_ros2.reader import read_ros2_messages as read
    return read(str(path), topics=topics)


JOINTS = [f'joint_{i}' for i in range(1, 8)]
#: The offline refilter bags' scene: the Gen3 moving past one ball.
BALL_SCENE = {
    'name': 'bag_test_ball', 'frame': 'base_link', 'joints': JOINTS,
    'start': [0.0, 0.26, 3.14, -2.27, 0.0, 0.96, 1.57],
    'waypoints': [[0.9, 0.6, 3.14, -1.8, 0.0, 0.96, 1.57]],
    'obstacles': [{'name': 'ball', 'shape': 'sphere', 'radius': 0.05,
                   'position': [0.4312, -0.2061, 0.4291]}],
}
