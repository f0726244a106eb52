# Fetch arm executor (glassloc_ros arm_executor). Poses in base_link, metres.
arm_executor:
  ros__parameters:
    trajectory_topic: arm_controller/joint_trajectory
    gripper_topic: gripper_controller/command
    joint_state_topic: /joint_states
    base_frame: base_link
    # Velocity limits are the Fetch URDF's times velocity_scale; acceleration/jerk are not published for the
    # Fetch: these are conservative choices (torso first, m/s^2 and m/s^3; arm joints rad/s^2, rad/s^3).
    velocity_scale: 0.5
    acceleration_limits: [0.3, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5, 1.5]
    jerk_limits: [3.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
    viewpoints_file: ""          # "" = config/viewpoints.yaml
    # Collision scene: the table top slab and the tray floor (matches the simulator's default scene as placed by
    # config/fetch_bridge.yaml: table top at z = 0.73, 0.72 m ahead; tray centred 1.04 m ahead).
    table_center_xyz: [0.72, 0.0, 0.715]
    table_size_xyz: [0.8, 1.2, 0.03]
    tray_center_xyz: [1.04, 0.0, 0.73]
    tray_size_xyz: [0.25, 0.35, 0.006]
    place_drop_m: 0.01
    gripper_force_n: 40.0
    goal_tolerance: 0.02         # rad / m, final-state check after each trajectory
    timeout_margin_s: 5.0
    state_rate_hz: 2.0
