"""filter_lifecycle_node: filter_node as a managed (lifecycle) node.

The same filter, parameters and topics as filter_node (:class:`FilterBase`),
driven by the ``lifecycle_msgs`` services (``~/change_state``,
``~/get_state``; ``ros2 lifecycle set /filter_lifecycle_node configure``):

- **configure** loads the robot (``robot_description`` or ``urdf_path``), the
  SRDF and ``scene_file``, builds the filter and creates the publishers and
  subscriptions; inputs are received from here on. Failure (a missing URDF,
  a bad scene): FAILURE, the reason logged, the node stays unconfigured. The
  robot from the ``robot_description`` topic is refused here: it comes
  asynchronously, after the transition would have to answer.
- **activate** starts the tick; it succeeds once configured, as a lifecycle
  manager that brings a stack up in order expects (the arm's driver often
  starts after the filter). Without valid inputs (no joint state or nominal
  yet, a stale one, a refused one) the active node publishes zero every tick
  and says why in ``/diagnostics``, and activate logs that reason once at WARN.
  Only what cannot work is refused, at configure (no robot, a bad scene).
- **deactivate** stops the tick and publishes zero: a zero velocity array
  and (trajectory output) a trajectory at rest at the last joint state.
- **cleanup** and **shutdown** (from any state) publish zero (the array three
  times, waiting for acknowledgements, as on exit) and destroy the
  timers, subscriptions and publishers configure made; configure can run again.
"""
from __future__ import annotations

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from cbf_filter.nodes.filter_node import PARAMS, FilterBase
from cbf_filter.nodes.params import StartupError
from cbf_filter.nodes.process import run
from cbf_filter.nodes.robot_config import load_robot, load_scene_param
from cbf_filter.nodes.robot_source import log_robot

__all__ = ['PARAMS', 'LifecycleFilterNode', 'main']

NO_TOPIC_ROUTE = ('the managed node takes its robot from the robot_description or urdf_path '
                  'parameter; the robot_description topic route is not supported here (the '
                  'URDF arrives after configure has to answer): pass robot_description as a '
                  'parameter, or use filter_node')
SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class LifecycleFilterNode(FilterBase, LifecycleNode):
    """The managed filter: see the module docstring for the transitions."""

    def __init__(self, **node_args) -> None:  # node_args: rclpy Node's (context, namespace, ...)
        super().__init__('filter_lifecycle_node', **node_args)
        self.not_ready = 'the node is not configured'

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            robot = load_robot(self.p)
            if robot is None:
                raise StartupError(NO_TOPIC_ROUTE)
            log_robot(self.get_logger(), robot)
            self.open_filter(robot, load_scene_param(self.p['scene_file']))
        except StartupError as exc:
            self.get_logger().error(f'configure failed, staying unconfigured: {exc}')
            return FAILURE
        self.get_logger().info(f'configured: {robot.n} joints, {len(self.scene)} obstacles; '
                               'receiving inputs, not commanding until activated')
        return SUCCESS

    def tick(self) -> None:
        """filter_node's tick; until both inputs have arrived (where filter_node
        publishes nothing) the active managed node commands zero."""
        if self.out.cmd is not None and not self.out.cmd.stopped \
                and (self.inputs.q_time is None or self.inputs.u_time is None):
            self.publish_zero()
        super().tick()

    def activation_refusal(self) -> str | None:
        """Why the inputs do not allow filtering now (None: they do)."""
        if self.inputs.errors:
            key, why = next(iter(self.inputs.errors.items()))
            return f'{key} input refused: {why}'
        topic = self.resolve_topic_name('joint_states')
        if self.inputs.q is None:
            return f'no joint state accepted yet on {topic}'
        age = self.now_s() - self.inputs.q_time
        if age > self.settings.timeout:
            return (f'the last joint state on {topic} is {age * 1e3:.0f} ms old '
                    f'(command_timeout {self.settings.timeout * 1e3:g} ms)')
        return None

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        why = self.activation_refusal()
        if why is not None:
            self.get_logger().warning(f'activated without valid inputs: {why}; commanding zero '
                                      'until they are')
        self.ticks.overruns.resume()  # the pause is no overrun
        self.start_timers()
        self.log_started()
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.stop_timers()
        self.publish_zero()
        self.ticks.state = 'waiting'
        self.ticks.state_log.reset()
        self.get_logger().warning(f'deactivated: zero velocity published on '
                                  f'{self.out.cmd.topic_name}; not commanding until activated')
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release('the node is not configured (cleaned up)')
        self.get_logger().info('cleaned up: filter, topics and timers released')
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release('the node is shut down')
        self.get_logger().info(f'shut down from {state.label}')
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release('the node is not configured (after an error)')
        self.get_logger().error(f'error in {state.label}: released, now unconfigured')
        return SUCCESS


def main(args=None) -> int:
    return run(LifecycleFilterNode, 'filter_lifecycle_node', args)


if __name__ == '__main__':
    raise SystemExit(main())
