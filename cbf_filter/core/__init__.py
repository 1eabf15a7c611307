"""The ROS-free core, one subpackage per concept, each importing only those
before it: ``robot`` (model, description, kinematics, limits) -> ``obstacles``
(scenes, depth clouds) -> ``distance`` (the distance model, its bounds, lazy
rows, the cloud as pairs) -> ``methods`` (the barrier methods, their
configuration, construction, QP, risk, sampling) -> ``filter`` (the tick, the
command's motion, its validity and execution). ``paths`` and ``stamps`` stand
beside them.

Dependency rule (checked by test/test_architecture.py): modules here import
only each other and plain Python libraries (numpy, pinocchio, coal, Clarabel,
OSQP, PyYAML, ...), never rclpy, a ROS message package, or
``cbf_filter.planner`` / ``cbf_filter.nodes`` / ``cbf_filter.tools``.
"""
