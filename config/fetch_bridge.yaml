# pybullet Fetch bridge (glassloc_sim fetch_bridge).
fetch_bridge:
  ros__parameters:
    scene_file: ""              # a scene spec JSON from glassloc_sim.scenes; "" = empty table and tray
    physics_hz: 240.0           # physics and position-control rate
    real_time_factor: 1.0       # 2.0 = twice as fast as wall time (if the CPU keeps up)
    joint_state_rate_hz: 50.0
    object_pose_rate_hz: 10.0   # ground-truth poses on sim/object_poses (evaluation only)
    gui: false
    publish_clock: true         # /clock (rosgraph_msgs/Clock) with the physics' time from 0
    clock_rate_hz: 100.0
    use_sim_time: false         # true: stamp joint states / object poses with sim time (set it on every node)
    world_frame: world
    # base_xyz_yaw: the base pose of config/world.yaml unless set here
    # Start above the table at the 'left' capture viewpoint (torso + 7 arm joints).
    initial_positions: [0.3085, -0.3106, -0.5091, 2.1142, 1.5202, -1.4959, 2.16, 1.6646]
