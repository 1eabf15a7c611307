# cbf_filter node parameters for the Kinova Gen3: every parameter of every node, with its
# description, [unit] and range; the Gen3's values where it needs its own, else the defaults.
# Generated from the code: python -m cbf_filter.nodes.reference --write config/gen3_filter.yaml
# Use: ros2 run cbf_filter filter_node --ros-args --params-file config/gen3_filter.yaml
#
# For your arm, copy this file and set:
#   joints             (/**) the velocity controller's joint order
#   urdf_path          (/**) your URDF (or robot_description; both empty: the /robot_description topic)
#   srdf_path          (/**) your SRDF, if it is not beside the URDF or on /robot_description_semantic
#   joint_limits_file  (/**) your MoveIt config's joint_limits.yaml (the joints' acceleration limits; or acceleration_limits)
#   controller_rate_hz (/**) your controller manager's update_rate
#   scene_file         (filter_node) the static obstacles of your cell (docs/scenes.md)
#   cloud_topic        (filter_node) a depth camera's PointCloud2, with camera_position and camera_quaternion (docs/perception.md)
#   joint_count        (command_watchdog) your number of joints (route:=velocity)
#
# "runtime" parameters may be changed with `ros2 param set`, to stricter values only unless
# allow_runtime_relaxation is true; the others are read-only once the node runs. Doubles need
# a decimal point (1.0, not 1): ROS parameters are typed.
#
# Keys apply under any namespace (docs/integration.md#namespaces): /**/<node> is that node
# name in any namespace; /** (last, so that -p on the command line wins) reaches every node
# and holds only the robot parameters (the robot, its acceleration limits, its controller's
# rate), which mean the same in every node. A renamed node (-r __node:=my_filter) needs its
# own /**/my_filter block.

/**/filter_node:
  ros__parameters:
    # Scene name (config/scenes/<name>.yaml) or YAML path; empty = no static obstacles
    scene_file: ""
    # Filter method sampled_cbf | linearized_sdf | passthrough runtime (passthrough < {linearized_sdf, sampled_cbf} (in braces: neither is stricter))
    method: "sampled_cbf"
    # Allow method passthrough (no filtering: benchmarks); diagnostics stay at WARN once it was used
    allow_passthrough: false
    # Allow run-time parameter changes that loosen the filter (otherwise only stricter values are taken); diagnostics stay at WARN once one was taken
    allow_runtime_relaxation: false
    # Filter tick rate (dt = 1/rate_hz) [Hz] [1, 1000]
    rate_hz: 100.0
    # Target violation probability; sets the sample count when samples = 0 (0, 1) runtime (lower is stricter)
    risk: 0.2
    # Samples per tick; 0 = from risk (Lemma 3) [0, 100000] runtime (higher is stricter)
    samples: 0
    # Confidence parameter of the scenario bound (0, 1)
    beta: 0.05
    # CBF gain (class-K slope); kappa*dt is capped at 1 [1/s] (0, 1000000] runtime (lower is stricter)
    kappa: 100.0
    # Safe set is h >= margin [m] [0, 1]
    margin: 0.003
    # Fraction of the URDF velocity limits (0, 1] runtime (lower is stricter)
    velocity_scale: 1.0
    # Reachable ball uses dt * latency_factor [1, 100]
    latency_factor: 1.0
    # T, the time a command is proven for (at least one period): ~/filtered_command expires at T; ~/filtered_trajectory travels u x T and is at rest at T + period/2; 0 = 1.5 periods [s] [0, 1]
    command_validity: 0.0
    # Fraction of the period a tick may compute; past it the tick answers on time with a command that needs no construction: the nominal scaled by the Lipschitz bound, or a certified linearised step (state deadline); 0 = no deadline [0, 1]
    tick_budget: 0.6
    # Command output: trajectory publishes ~/filtered_trajectory (JointTrajectory, for joint_trajectory_controller) besides ~/filtered_command; velocity publishes ~/filtered_command only (Float64MultiArray, for a forward command controller behind command_watchdog) trajectory | velocity
    command_out_type: "trajectory"
    # SCHED_FIFO priority of the node's thread when the system permits (one WARN line when not; ros2_control's controller manager default); 0 = off [0, 99]
    thread_priority: 50
    # Sampler seed [0, 2147483647]
    seed: 0
    # Command when the method fails: zero, or recover (one linearised-SDF step away, else zero) zero | recover
    fallback: "zero"
    # The fallback when the scene has moving obstacles (a stopped arm can still be hit) zero | recover
    moving_fallback: "recover"
    # recover: the step away asks for d_dot >= gain x (margin - d) per close pair (soft when the box cannot) [1/s] (0, 1000000]
    recovery_gain: 100.0
    # Moving obstacles: also keep the distance they travel in this time (at their speed bound) [s] [0, 10]
    moving_clearance_time: 0.3
    # sampled_cbf: rebuilds with the failing point of the QP step (its end point, or a dip inside it) added as a sample [0, 20]
    verify_rounds: 3
    # sampled_cbf: the end point is accepted when its clearance is at least this x margin [0, 1]
    verify_fraction: 0.9
    # sampled_cbf: smallest scale of the input set and reachable ball, which follow the nominal speed (1 = the paper's fixed ball) (0, 1]
    min_ball_scale: 0.1
    # sampled_cbf: near obstacles a body moves at most this x clearance + 1 mm per tick; 0 = off [0, 100]
    step_per_clearance: 0.0
    # With acceleration limits: the share of the clearance beyond the margin that a command's bend toward a new velocity may use; the rate box (a x dt per tick) narrows near obstacles so the arm turns more slowly there; 0 = always the whole box [0, 1]
    lag_fraction: 0.25
    # With acceleration limits: the narrowest rate box, as a fraction of a x dt (0, 1]
    min_rate_fraction: 0.1
    # sampled_cbf: a constructed tick first tries the previous barrier with only d refitted to its samples and keeps it where it passes the nominal unchanged and the step verifies (support 1); false = build every time
    reuse_barrier: true
    # Barrier Hessian structure full | diagonal | aligned
    structure: "aligned"
    # QP barrier row: exact (SOCP) or conservative linear (OSQP) exact | linear
    barrier_form: "exact"
    # linearized_sdf: pairs closer than this get a row [m] (0, 10]
    activation_distance: 0.1
    # Zero output when the nominal command or joint state is older than this (arrival age on the node's ROS clock: sim time with use_sim_time) [s] (0, 10] runtime (lower is stricter)
    command_timeout: 0.1
    # Zero output when the joint state is older than this by its header stamp (arrival age plus the delivery lag): the last command predicts the arm over about one period, not over many commands it may or may not have executed [s] (0, 10]
    max_state_age: 0.05
    # How far a stamp (joint_states, cloud, nominal trajectory) may be ahead of this node's clock; farther is refused as stale with its offset (unsynchronised clocks: docs/safety.md#clocks). Behind, max_state_age, cloud_timeout and a trajectory's last point are the limits [s] [0, 10]
    clock_tolerance: 0.05
    # joint_states are stamped on another clock than this node's: their delay is measured against the smallest delay seen, not this clock, so a constant delay is invisible (the state prediction does not cover it); default: every stamp is judged on this clock. Replay a bag with use_sim_time instead
    accept_foreign_clock: false
    # A nominal trajectory stamped ahead waits for its stamp (the previous nominal runs until then); one stamped farther ahead of this clock is refused [s] [0, 100]
    nominal_max_lead: 1.0
    # Rate of /diagnostics (also sent on every state change) [Hz] [0.1, 100]
    diagnostics_rate_hz: 5.0
    # Rate of ~/markers; 0 = off [Hz] [0, 100]
    markers_rate_hz: 10.0
    # Refuse (not clip) a nominal command whose magnitude on a joint exceeds this times its URDF velocity limit [1, 1000000]
    max_nominal_factor: 10.0
    # Refuse a joint state moving a joint by more than this + 3 x velocity limit x elapsed since the last accepted one [rad] [0, 10]
    max_jump: 0.2
    # Refuse an obstacles MarkerArray that would make more obstacles than this (scene_file + markers) [1, 100000]
    max_obstacles: 256
    # sensor_msgs/PointCloud2 topic of a depth camera whose points are obstacles; empty = no cloud (the filter sees only the scene and markers)
    cloud_topic: ""
    # frame_id the clouds must be stamped in (others are refused, with their frame)
    cloud_frame: "camera_optical_frame"
    # Origin of cloud_frame in the scene frame (tf2_echo <scene frame> <cloud_frame>: Translation) [m]
    camera_position: [0.0, 0.0, 0.0]
    # Orientation (x, y, z, w) of cloud_frame in the scene frame (tf2_echo: Rotation in Quaternion); normalised, zero refused
    camera_quaternion: [0.0, 0.0, 0.0, 1.0]
    # Range crop in the sensor frame: points nearer are dropped [m] [0, 100]
    cloud_min_range: 0.1
    # Range crop: points farther are dropped [m] (0, 100]
    cloud_max_range: 3.0
    # Workspace box, lower corner (scene frame): points outside are dropped [m]
    cloud_workspace_min: [-1.2, -1.2, -0.05]
    # Workspace box, upper corner [m]
    cloud_workspace_max: [1.2, 1.2, 1.6]
    # Voxel edge of the cloud filter [m] [0.001, 1]
    voxel_size: 0.02
    # Voxels with fewer points are dropped (speckle) [1, 100000]
    min_points_per_voxel: 2
    # Refuse a cloud (with the count) that keeps more voxels than this, rather than slow down [1, 10000000]
    max_voxels: 30000
    # The unseen space this deep behind every seen cell (away from the camera) counts as occupied: a camera sees only the faces turned to it; 0 = off [m] [0, 10]
    cloud_shadow_depth: 0.0
    # Self-filter: cloud points within this of the arm's (scaled) collision bodies are removed (MoveIt's padding) [m] [0, 1]
    self_filter_padding: 0.05
    # Self-filter: the bodies are scaled by this first (MoveIt's scale) [1, 10]
    self_filter_scale: 1.0
    # Zero output when the newest accepted cloud is older than this (nav2 source_timeout); 0 = never stale [s] [0, 100]
    cloud_timeout: 0.5
    # Speed cloud points may have (they carry none): the clearance to the cloud keeps speed x (age + horizon). The default is ISO/TS 15066's 1.6 m/s for people: lower it only for a cell where nothing the camera sees moves faster [m/s] [0, 10]
    max_obstacle_speed: 1.6
    # Clouds stamped closer than 1/rate after the last one handled are dropped unread; 0 = no limit [Hz] [0, 1000]
    cloud_max_rate: 30.0
    # A cloud is refused when no joint state is this close to its stamp (the self-filter needs the arm where the camera saw it); unstamped joint states count at their arrival [s] [0, 10]
    joint_tolerance: 0.05
    # Subscribe cloud_topic best effort (for a camera publishing sensor-data QoS); default reliable, depth 1 (a best-effort reader loses a multi-megabyte cloud with any lost fragment)
    cloud_best_effort: false
    # Refuse a cloud message larger than this unread (640x480 x 32-byte points is 9.8 MB) [B] [1, 2147483647]
    cloud_max_bytes: 64000000
    # Where clouds are received and preprocessed: process = a child process that subscribes to cloud_topic itself and sends back the kept voxels (the cloud never takes the filter's GIL); thread = a worker thread in the filter (docs/perception.md: measured) process | thread
    cloud_preprocess: "process"

# filter_lifecycle_node (lifecycle:=true in launch/filter.launch.py) is the same filter under
# its own name: the /**/filter_node values (kept equal by test/test_docs.py).
/**/filter_lifecycle_node:
  ros__parameters:
    scene_file: ""
    method: "sampled_cbf"
    allow_passthrough: false
    allow_runtime_relaxation: false
    rate_hz: 100.0
    risk: 0.2
    samples: 0
    beta: 0.05
    kappa: 100.0
    margin: 0.003
    velocity_scale: 1.0
    latency_factor: 1.0
    command_validity: 0.0
    tick_budget: 0.6
    command_out_type: "trajectory"
    thread_priority: 50
    seed: 0
    fallback: "zero"
    moving_fallback: "recover"
    recovery_gain: 100.0
    moving_clearance_time: 0.3
    verify_rounds: 3
    verify_fraction: 0.9
    min_ball_scale: 0.1
    step_per_clearance: 0.0
    lag_fraction: 0.25
    min_rate_fraction: 0.1
    reuse_barrier: true
    structure: "aligned"
    barrier_form: "exact"
    activation_distance: 0.1
    command_timeout: 0.1
    max_state_age: 0.05
    clock_tolerance: 0.05
    accept_foreign_clock: false
    nominal_max_lead: 1.0
    diagnostics_rate_hz: 5.0
    markers_rate_hz: 10.0
    max_nominal_factor: 10.0
    max_jump: 0.2
    max_obstacles: 256
    cloud_topic: ""
    cloud_frame: "camera_optical_frame"
    camera_position: [0.0, 0.0, 0.0]
    camera_quaternion: [0.0, 0.0, 0.0, 1.0]
    cloud_min_range: 0.1
    cloud_max_range: 3.0
    cloud_workspace_min: [-1.2, -1.2, -0.05]
    cloud_workspace_max: [1.2, 1.2, 1.6]
    voxel_size: 0.02
    min_points_per_voxel: 2
    max_voxels: 30000
    cloud_shadow_depth: 0.0
    self_filter_padding: 0.05
    self_filter_scale: 1.0
    cloud_timeout: 0.5
    max_obstacle_speed: 1.6
    cloud_max_rate: 30.0
    joint_tolerance: 0.05
    cloud_best_effort: false
    cloud_max_bytes: 64000000
    cloud_preprocess: "process"

/**/mock_arm:
  ros__parameters:
    # Scene name or YAML path whose start is the initial configuration (when initial_positions is empty)
    scene_file: ""
    # initial_positions: [...]   # Start configuration, one per joint; empty = scene start or zeros (clamped to the limits) [rad] (empty by default: an empty list cannot be written in a params file)
    # Integration and joint_states rate [Hz] [1, 2000]
    rate_hz: 100.0
    # First-order velocity lag time constant; 0 = none [s] [0, 10]
    lag_tau: 0.0
    # Gaussian noise on the published positions [rad] [0, 1]
    noise_std: 0.0
    # Delay before a received command or trajectory acts [s] [0, 1]
    latency: 0.0
    # Driver-side stand-in: stop a velocity command older than this (a forward command controller holds it); 0 = hold it, as the controller does; trajectories are not affected [s] [0, 10]
    command_timeout: 0.1
    # Rate of ~/execution (also sent on the way out) [Hz] [0.1, 100]
    execution_rate_hz: 10.0
    # Noise seed [0, 2147483647]
    seed: 0
    # arm_acceleration: [...]   # The arm's joint acceleration limits: one value or one per joint; empty = the robot's (joint_limits_file, acceleration_limits); [0.0] = none (the velocity changes at once) [rad/s^2] (empty by default: an empty list cannot be written in a params file)

/**/waypoint_follower:
  ros__parameters:
    # Scene name (config/scenes/<name>.yaml) or YAML path with the waypoints
    scene_file: "window"
    # Command rate [Hz] [1, 1000]
    rate_hz: 100.0
    # Proportional gain [1/s] (0, 100]
    kp: 1.0
    # Fraction of the URDF velocity limits the command may use (0, 1]
    velocity_scale: 0.5
    # Switch to the next waypoint within this distance [rad] (0, 10]
    switch_tolerance: 0.01
    # Switch when progress stalls this long (not the final waypoint) [s] (0, 3600]
    stall_time: 3.0
    # Progress that counts as not stalled [rad] [0, 10]
    stall_progress: 0.01
    # Shift the rest of the route (scene's static obstacles) when the arm stalls
    replan: false

/**/command_watchdog:
  ros__parameters:
    # Publish zero velocity when the newest valid command is older than this (a command carrying an expiry: at the earlier of the two) [s] (0, 10]
    timeout: 0.1
    # Publish the zero this long before a command's expiry (its wake-up and the transport to the controller; see docs/safety.md) [s] [0, 1]
    expiry_lead: 0.0
    # Rate of the braking and zero commands while no valid command is in force [Hz] [1, 1000]
    rate_hz: 100.0
    # Values per command; 0 = the number of joints, else the length of the first command (no zeros before it) [0, 1000]
    joint_count: 7
    # Rate of /diagnostics (also sent on every state change) [Hz] [0.1, 100]
    diagnostics_rate_hz: 1.0

/**/mock_camera:
  ros__parameters:
    # Scene name or YAML path of what the camera sees (its own obstacles; empty = only the arm)
    scene_file: ""
    # Ray-cast the arm's collision bodies at the newest joint_states (and wait for the first one)
    render_arm: true
    # Frames per second (static obstacles are cast once; the arm and moving ones per frame: ~3 ms at 160x120, ~30 ms at 640x480 here) [Hz] [0.1, 100]
    rate_hz: 10.0
    # Image width [px] [1, 4096]
    width: 160
    # Image height [px] [1, 4096]
    height: 120
    # Horizontal field of view [deg] [1, 170]
    fov_deg: 70.0
    # Optical frame origin in the scene frame [m]
    camera_position: [1.2, -1.2, 1.0]
    # Optical frame orientation (x, y, z, w) in the scene frame; all zero = looking at camera_target
    camera_quaternion: [0.0, 0.0, 0.0, 0.0]
    # Point looked at when camera_quaternion is all zero (image up = scene +z; +y when looking straight down) [m]
    camera_target: [0.3, 0.0, 0.3]
    # frame_id of the published clouds
    frame_id: "camera_optical_frame"
    # No return beyond this [m] [0.1, 100]
    max_range: 4.0
    # Gaussian noise along each ray [m] [0, 1]
    noise_std: 0.002
    # Fraction of pixels without a return [0, 0.99]
    dropout: 0.01
    # Noise seed [0, 2147483647]
    seed: 0

/**:
  ros__parameters:
    # Joint order of the commands; empty = the URDF's movable joints
    joints: ["joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6", "joint_7"]
    # URDF XML (ROS convention); empty = urdf_path, or the robot_description topic when both are empty
    robot_description: ""
    # SRDF XML (disabled self-collision pairs); empty = srdf_path, the SRDF beside the URDF or the robot_description_semantic topic
    robot_description_semantic: ""
    # URDF file or package:// URI (an SRDF beside it or in ../srdf/ is used); empty = robot_description
    urdf_path: "package://cbf_filter/urdf/gen3.urdf"
    # SRDF file or package:// URI; empty = robot_description_semantic, found beside the URDF, or the topic
    srdf_path: ""
    # package_path: [...]   # Folders holding package:// packages (a package folder or its parent), searched before the ament index (AMENT_PREFIX_PATH) (empty by default: an empty list cannot be written in a params file)
    # Collision meshes as their convex hulls (conservative, fast) or exact hull | mesh
    collision_geometry: "hull"
    # Topic route: how long to wait for robot_description_semantic after the URDF, then go on without an SRDF [s] [0, 600]
    semantic_timeout: 2.0
    # MoveIt joint_limits.yaml (file or package:// URI): each joint's max_acceleration (and max_jerk); empty = acceleration_limits, or none
    joint_limits_file: "package://cbf_filter/config/gen3_joint_limits.yaml"
    # acceleration_limits: [...]   # Joint acceleration limits: one value for every joint or one per joint (robot order); replaces the file's accelerations; empty = from joint_limits_file, or none (the guarantee then assumes instant velocity changes) [rad/s^2] (empty by default: an empty list cannot be written in a params file)
    # Update rate of the controller that executes the commands (the controller manager's update_rate): a joint_trajectory_controller samples a trajectory once per period and holds it; 0 = continuous [Hz] [0, 10000]
    controller_rate_hz: 100.0
