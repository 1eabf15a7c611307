"""The ROS-free core: robot model, scene, kinematics, distances, sampling,
risk bounds, barrier construction, QPs, the methods and the safety filter.

Dependency rule (checked by test/test_architecture.py): modules here import
only each other and plain Python libraries (numpy, pinocchio, coal, Clarabel,
OSQP, PyYAML, ...), never rclpy, a ROS message package, or
``cbf_filter.planner`` / ``cbf_filter.nodes`` / ``cbf_filter.tools``.
"""
