# diagnostic_aggregator (Jazzy) analyzers for cbf_filter's statuses on /diagnostics.
# Keys as in diagnostics' ros2-jazzy sources (31372a2bd07b89ee4b77e7c60c7fdc00f7df5f11); checked
# by test/test_integration_configs.py. The aggregator's node is always named "analyzers":
#   ros2 run diagnostic_aggregator aggregator_node --ros-args \
#     --params-file $(ros2 pkg prefix cbf_filter)/share/cbf_filter/config/diagnostics_aggregator.yaml
# Status names follow diagnostic_updater's "<node>: <task>" with the node's fully qualified
# name (diagnostic_updater.use_fqn: true): "/filter_node: safety filter",
# "/arm1/command_watchdog: command watchdog". "contains" matches them in any namespace and
# under any node name; "expected" makes a missing one show as an error (write your own
# names there, or drop it). More in docs/integration.md#diagnostics.

analyzers:
  ros__parameters:
    path: Robot
    cbf_filter:
      type: diagnostic_aggregator/AnalyzerGroup
      path: Safety
      analyzers:
        filter:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Safety filter
          contains: [': safety filter']
          expected: ['/filter_node: safety filter']
          timeout: 2.0   # [s] stale after this; the filter sends at diagnostics_rate_hz (5 Hz)
        watchdog:
          type: diagnostic_aggregator/GenericAnalyzer
          path: Command watchdog
          contains: [': command watchdog']
          expected: ['/command_watchdog: command watchdog']
          timeout: 2.0   # [s]
