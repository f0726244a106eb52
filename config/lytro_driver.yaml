# Lytro driver (node lytro_driver). Defaults to the loopback camera emulator (lytro_emulator, port 5678).
# For the real first-generation camera, join its Wi-Fi network and set host: "10.100.1.1" (access-point mode).
lytro_driver:
  ros__parameters:
    host: "127.0.0.1"
    port: 5678
    connect_timeout_s: 5.0
    io_timeout_s: 10.0
    retries: 3               # reconnect-and-resume attempts per download
    chunk_size: 262144       # bytes per READ request
    integrity_retries: 2     # re-downloads after a sha1 failure
    save_dir: "/tmp/glassloc_lytro"
    topic: "light_field"
    encoding: "rgb16"        # rgb8 | rgb16 | 32FC3
    publish_raw: false       # also put the .lfp bytes into every published LightField
    frame_id: "lf_camera_optical"
    world_frame_id: "world"
    pose_source: "joint_states"   # or "fixed" (uses fixed_T_world_cam)
    joint_states_topic: "/joint_states"
    fk: "glassloc_ros.arm:camera_pose"   # FK to the camera optical frame in base_link (includes hand-eye)
    fk_joints: [""]          # empty: glassloc_ros.arm.ARM_JOINTS
    T_world_base: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]   # x y z qx qy qz qw
    T_fk_cam: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]       # extra hand-eye if the FK ends at the flange
    fixed_T_world_cam: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    max_joint_gap_s: 0.2
    pose_wait_s: 5.0         # longest wait for joint states before the trigger and after the download
