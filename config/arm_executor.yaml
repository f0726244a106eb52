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
    # Collision scene: the table top slab and the tray (floor + 4 walls). Defaults: config/world.yaml's table and
    # tray in base_link through its base_xyz_yaw (table_center_xyz [0.72, 0, 0.715], table_size_xyz [0.8, 1.2,
    # 0.03], tray_center_xyz [1.04, 0, 0.73] = centre of its bottom face, tray_size_xyz [0.25, 0.35, 0.04] = outer
    # x, y, wall height, tray_wall_m 0.006, tray_yaw 0 rad about z). Set them here only for a scene that
    # world.yaml does not describe.
    place_drop_m: 0.01                   # held object's lowest point this far above the tray floor at release
    place_order: pack                    # tray release positions: pack (far + lateral first) | centre
    place_step_m: 0.04                   # spacing of the tray release positions, along and across
    # Simulation only: the bridge's ground-truth object shapes (other objects become obstacles, the grasped one is
    # carried). "" = parameter boxes only (a real robot). Objects older than object_poses_max_age_s: request fails.
    object_poses_topic: ""               # e.g. sim/object_poses
    object_poses_max_age_s: 2.0
    # true: a request with no fresh array fails (the bridge's ground truth must be there); false: it plans against
    # no objects (perceived objects: none before the first detection)
    object_poses_required: true
    # World-frame box [x_min, y_min, z_min, x_max, y_max, z_max] the arm stays out of while moving between
    # viewpoints (the table top where glassware stands; uses T_world_base); all equal = off
    viewpoint_keepout: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    unknown_object_above_m: 0.02         # no object shape at the grasp: a cylinder of the grasp width, table to
                                         # this far above the grasp point, is carried
    gripper_force_n: 40.0
    goal_tolerance: 0.02         # rad / m, final-state check after each trajectory
    timeout_margin_s: 5.0
    state_rate_hz: 2.0
    # ---- pick action (~/pick, glassloc_msgs/Pick; docs/arm.md "pick action") ----
    default_viewpoints: [left, right]    # used when a goal names none (names from viewpoints_file)
    # The stages it calls, in order: capture at each viewpoint, build the DLV from those captures, detect.
    capture_service: /lytro_driver/capture          # or /lightfield_player/capture (light fields from files)
    build_volume_service: /dlv_builder/build_volume
    detect_service: /grasp_detector/detect_grasps
    service_wait_s: 5.0                  # a service that does not appear in this time fails the stage
    capture_timeout_s: 120.0             # wall seconds for each answer (a stage fails, never hangs)
    build_timeout_s: 600.0
    detect_timeout_s: 300.0
    # The detector's grasps are in world_frame (the DLV frame); the executor takes base_link, so it needs
    # T_world_base: "parameter" = the T_world_base below (x y z qx qy qz qw, as the Lytro driver's);
    # "object_poses" = the bridge's base_link marker on object_poses_topic (simulation ground truth).
    world_frame: world
    base_pose_source: parameter
    T_world_base: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
