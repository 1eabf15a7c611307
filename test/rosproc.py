"""Helpers shared by the node tests (test_nodes.py, test_faults.py, ...): a node
started as its own process with its output in a log file, stopped with
SIGINT like ``ros2 run`` on Ctrl-C, a probe node, the loop that drives a
filter's inputs while spinning it (:class:`InputLoop`), a params file as rcl
reads it (:func:`rcl_params`), and RViz sphere markers."""
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from visualization_msgs.msg import Marker

from cbf_filter.tools.rosprocs import stop


GEN3 = 'package://cbf_filter/urdf/gen3.urdf'
BOOT = 60.0  # s: a node's first output on a loaded machine (cold imports), not a timing claim
EVENTUALLY = 10.0  # s: a running node's reaction to an input, on a loaded machine (not a timing claim)


class InputLoop:
    """Spins a test node's executor while publishing the inputs it drives every
    10 ms (:meth:`publish_inputs`, the subclass's; nothing while ``publishing`` is
    False), the way the node tests watch a filter react."""

    PERIOD = 0.01  # s between two sends (100 Hz, the filter's default rate)

    def __init__(self, node, executor) -> None:
        self.node, self.ex = node, executor
        self.publishing, self._next = True, 0.0
        self.params = None  # a SetParameters client, for set_params

    def publish_inputs(self) -> None:
        """Publish the inputs once."""
        raise NotImplementedError

    def _publish(self) -> None:
        now = time.monotonic()
        if not self.publishing or now < self._next:
            return
        self._next = now + self.PERIOD
        self.publish_inputs()

    def spin(self, seconds: float) -> None:
        """Spin (and publish) for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._publish()
            self.ex.spin_once(timeout_sec=0.002)

    def wait(self, pred, timeout: float) -> bool:
        """Spin (and publish) until ``pred()`` holds; False after ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self._publish()
            self.ex.spin_once(timeout_sec=0.002)
            if pred():
                return True
        return False

    def set_params(self, **values) -> list:
        """Set parameters through ``self.params`` (spinning meanwhile); their results."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter
        assert self.params.wait_for_service(timeout_sec=5.0)
        req = SetParameters.Request(parameters=[
            Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
        fut = self.params.call_async(req)
        assert self.wait(fut.done, 5.0), 'set_parameters timed out'
        return fut.result().results


def gen3_overrides() -> list:
    """``parameter_overrides`` of a node built in-process on the Gen3 (without
    a robot it would wait for the robot_description topic)."""
    from rclpy.parameter import Parameter
    return [Parameter('urdf_path', value=GEN3)]


def start_node(tmp_path: Path, node: str, *args: str, tag: str = '', gen3: bool = True,
               env: dict | None = None) -> subprocess.Popen:
    """``python -m cbf_filter.nodes.<node> --ros-args <args>``; its output
    goes to ``tmp_path/<node><tag>.log`` (``p.log``). ``gen3``: the robot is
    the package's Gen3 (``urdf_path``, before ``args`` so that they can
    override it); without it and without a robot in ``args`` the node waits
    for the ``robot_description`` topic. ``env``: added to the environment."""
    log = tmp_path / f'{node}{tag}.log'
    fh = open(log, 'w')  # noqa: SIM115 (closed by stop_node)
    robot = ['-p', f'urdf_path:={GEN3}'] if gen3 else []
    p = subprocess.Popen([sys.executable, '-m', f'cbf_filter.nodes.{node}', '--ros-args', *robot,
                          *args],
                         stdin=subprocess.DEVNULL, stdout=fh, stderr=subprocess.STDOUT,
                         env=dict(os.environ, PYTHONUNBUFFERED='1', **(env or {})))
    p.log, p.fh = log, fh
    return p


def stop_node(p: subprocess.Popen, timeout: float = 8.0) -> int | None:
    """A node of :func:`start_node` stopped (``rosprocs.stop``: SIGINT, then
    kill after ``timeout``) and its log closed; the exit code (None if killed)."""
    rc = stop({'node': p}, timeout)['node']
    p.fh.close()
    return rc


@contextmanager
def probe_node(name: str):
    """A test's own rclpy node, on its own context, with an executor:
    ``with probe_node('x') as (node, ex): ...``."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        yield node, ex
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def query_service(client, request, spin_until, answer: float = 7.0, attempts: int = 3):
    """The response to a call that changes nothing (a read), asked again when
    none came within ``answer`` s: a request or its response can be lost
    while two processes still discover each other (a loaded machine's
    service looked ready, and no answer came in 30 s). ``spin_until(pred,
    timeout)`` spins the caller's executor until ``pred()`` or the timeout."""
    for _ in range(attempts):
        future = client.call_async(request)
        if spin_until(future.done, answer):
            return future.result()
    raise AssertionError(f'{client.srv_name}: no answer in {attempts} attempts of {answer} s')


def _param_types() -> dict:
    from rclpy.parameter import Parameter
    return {Parameter.Type.BOOL: 'bool', Parameter.Type.INTEGER: 'int',
            Parameter.Type.DOUBLE: 'double', Parameter.Type.STRING: 'string',
            Parameter.Type.STRING_ARRAY: 'string_array',
            Parameter.Type.DOUBLE_ARRAY: 'double_array'}


def rcl_params(path: Path, node: str, namespace: str = '/') -> dict[str, tuple[str, object]]:
    """What a node named ``node`` in ``namespace`` gets from the params file
    ``path``, as rcl parses it: ``{dotted name: (type, value)}``."""
    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=['--ros-args', '--params-file', str(path)])
    try:
        n = rclpy.create_node(node, namespace=namespace, context=ctx,
                              automatically_declare_parameters_from_overrides=True)
        try:
            types = _param_types()
            out = {k: (types[p.type_], p.value)
                   for k, p in n.get_parameters_by_prefix('').items()
                   if k not in ('use_sim_time', 'start_type_description_service')}
        finally:
            n.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    return out


def sphere_marker(mid: int, pos, scale=(0.1, 0.1, 0.1), frame: str = 'base_link',
                  action: int = Marker.ADD, mtype: int = Marker.SPHERE, ns: str = 'test') -> Marker:
    """One marker as the filter's obstacle topic takes it."""
    m = Marker(ns=ns, id=mid, type=mtype, action=action)
    m.header.frame_id = frame
    m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in pos)
    m.pose.orientation.w = 1.0
    m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
    return m
