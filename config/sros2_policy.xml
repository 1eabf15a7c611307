<?xml version="1.0" encoding="UTF-8"?>
<!-- cbf_filter: an SROS2 access-control policy (sros2 policy format 0.2.0) for the
     demo's nodes; see docs/safety.md, "ROS 2 security (SROS2)". Written from the nodes'
     topic lists, not tried (the pip wheels' Fast DDS has no security plug-ins). -->
<policy version="0.2.0">
  <enclaves>
    <enclave path="/cbf/planner">
      <profiles>
        <profile ns="/" node="waypoint_follower">
          <topics publish="ALLOW"><topic>/filter_node/nominal_command</topic>
            <topic>/waypoint_follower/arrived</topic><topic>/rosout</topic>
            <topic>/parameter_events</topic></topics>
          <topics subscribe="ALLOW"><topic>/joint_states</topic></topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/cbf/filter">
      <profiles>
        <profile ns="/" node="filter_node">
          <topics subscribe="ALLOW"><topic>/joint_states</topic>
            <topic>/filter_node/nominal_command</topic><topic>/obstacles</topic></topics>
          <topics publish="ALLOW"><topic>/filter_node/filtered_command</topic>
            <topic>/filter_node/status</topic><topic>/filter_node/markers</topic>
            <topic>/diagnostics</topic><topic>/rosout</topic>
            <topic>/parameter_events</topic></topics>
          <!-- The node serves its parameter services (granted so that it can
               create them); no enclave below may request set_*. -->
          <services reply="ALLOW"><service>~describe_parameters</service>
            <service>~get_parameter_types</service><service>~get_parameters</service>
            <service>~list_parameters</service><service>~set_parameters</service>
            <service>~set_parameters_atomically</service></services>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/cbf/watchdog">
      <profiles>
        <profile ns="/" node="command_watchdog">
          <topics subscribe="ALLOW"><topic>/filter_node/filtered_command</topic></topics>
          <topics publish="ALLOW"><topic>/forward_velocity_controller/commands</topic>
            <topic>/diagnostics</topic><topic>/rosout</topic>
            <topic>/parameter_events</topic></topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/cbf/driver">
      <profiles>
        <profile ns="/" node="mock_arm">  <!-- or the driver's nodes -->
          <topics subscribe="ALLOW"><topic>/forward_velocity_controller/commands</topic>
            <topic>/joint_trajectory_controller/joint_trajectory</topic></topics>
          <topics publish="ALLOW"><topic>/joint_states</topic><topic>/mock_arm/execution</topic>
            <topic>/rosout</topic><topic>/parameter_events</topic></topics>
        </profile>
      </profiles>
    </enclave>
    <enclave path="/cbf/monitor">  <!-- an operator's read-only view -->
      <profiles>
        <profile ns="/" node="monitor">
          <topics subscribe="ALLOW"><topic>/diagnostics</topic><topic>/rosout</topic>
            <topic>/filter_node/status</topic><topic>/filter_node/markers</topic></topics>
          <services request="ALLOW"><service>/filter_node/get_parameters</service>
            <service>/filter_node/list_parameters</service>
            <service>/filter_node/describe_parameters</service></services>
        </profile>
      </profiles>
    </enclave>
  </enclaves>
</policy>
