"""The planner side: the waypoint follower and the route shift (replanning).

Dependency rule (checked by test/test_architecture.py): imports
``cbf_filter.core`` only, never rclpy, ``cbf_filter.nodes`` or
``cbf_filter.tools``.
"""
