# Lytro camera emulator (glassloc_sim lytro_emulator). Not a ROS node: `lytro_emulator --config <this file>`
# reads the section below (the ros__parameters layout keeps every file in config/ in one shape). Command-line
# options override it. It only ever binds loopback addresses.
lytro_emulator:
  ros__parameters:
    host: "127.0.0.1"
    port: 5678
    width: 320             # kept view size of the synthetic/scene camera; the raw is 10x (width + 8) px
    grid: 7                # kept views per axis (the camera decodes grid + 2)
    scene: ""              # scene spec to render at every trigger ("" = the synthetic plane below)
    ros: false             # with scene: camera pose from /joint_states + FK (glassloc_ros.arm.camera_pose)
    joint_states_topic: "/joint_states"
    objects_topic: "sim/object_poses"  # with ros: render objects where the bridge has them now ("" = spec poses)
    pose_time: "trigger"   # trigger: interpolate to the trigger time; latest: newest sample (bridge on sim time)
    # base_xyz_yaw: the base pose of config/world.yaml unless set here
    spp: 8
    seed: 0                # picture n renders with seed + n
    render: "kept"         # kept | extended (all 9x9 sub-apertures with margins)
    depth: 0.45            # synthetic textured plane depth (m)
    noise_std: 0.0
    chunk_limit: 65536
    drop_after_bytes: -1   # -1: never drop
    drop_times: 0
    corrupt_chunk: -1      # -1: never corrupt
    corrupt_times: 0
    delay: 0.0
