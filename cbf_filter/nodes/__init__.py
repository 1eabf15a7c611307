"""The ROS 2 nodes (rclpy): filter_node, mock_arm, waypoint_follower,
command_watchdog, and their shared parameter / message-conversion helpers.
Run one with ``python -m cbf_filter.nodes.<node>`` or ``ros2 run cbf_filter <node>``.

Dependency rule (checked by test/test_architecture.py): imports
``cbf_filter.core`` and ``cbf_filter.planner``, never ``cbf_filter.tools``.
"""
