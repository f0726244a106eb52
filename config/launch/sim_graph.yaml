# The simulated GlassLoc graph, with the settings of the pick demo and the grasp-success protocol (dlv mode):
#
#   . scripts/activate && glassloc_launch config/launch/sim_graph.yaml     # from the workspace root
#
# Nothing from the simulator's ground truth reaches perception or planning: the DLV and the grasp search use the
# fixed table-top workspace of config/world.yaml, the executor plans against the table, the tray and the objects
# the grasp detector perceived, and it places base_link in the world with T_world_base (config/world.yaml's base
# pose).
# Only the simulator itself (fetch_bridge publishing sim/object_poses, the emulator rendering what it shows)
# knows where the objects are. Numbers repeated from config/world.yaml and from the shipped grasp model's
# training settings are checked against those by the tests (test/test_sim_graph_config.py).
# Relative params_files are resolved against this file's folder; scene paths against the working directory.
nodes:
  - package: glassloc_sim
    executable: fetch_bridge
    params_files: [../fetch_bridge.yaml]
    params:
      scene_file: config/scenes/scene_a.yaml
      real_time_factor: 2.0
  - package: glassloc_sim
    executable: lytro_emulator
    # The Lytro protocol on 127.0.0.1:5678, rendering the bridge's scene at the arm's camera pose (96 px views,
    # 7x7, 4 samples per pixel: the grasp model's training renders).
    args: [--scene, config/scenes/scene_a.yaml, --ros, --port, "5678", --grid, "7", --width, "96", --spp, "4",
           --seed, "0"]
  - package: glassloc_ros
    executable: lytro_driver
    params_files: [../lytro_driver.yaml]
    params:
      host: 127.0.0.1
      port: 5678
      save_dir: captures
      pose_source: joint_states
      io_timeout_s: 120.0          # the emulator renders while the camera "exposes": allow for a loaded CPU
      T_world_base: [0.0, -0.72, -0.73, 0.0, 0.0, 0.7071067811865475, 0.7071067811865476]
  - package: glassloc_ros
    executable: dlv_builder
    params_files: [../dlv_builder.yaml]
    params:
      workspace_min: [-0.20, -0.17, -0.01]
      workspace_max: [0.20, 0.17, 0.16]
      voxel_size_m: 0.002
      num_depths: 64
      normalisation: eq3
      ray_range: viewpoint
      # The "no depth fits" glass cue of the ray differences aggregated over 3 x 3 px (docs/studies/dlv_cue.md):
      # high on glass, where eq. 3's volume keeps the refracted background. The grasp model is trained on it.
      cost_window_px: 3
      fusion: nofit
      # Only where two viewpoints see: a far corner one view alone sees shows its rays through glass as columns.
      cue_min_views: 2
      slice_heights_m: [0.02, 0.06, 0.10]
  - package: glassloc_ros
    executable: grasp_detector
    params_files: [../grasp_detector.yaml]
    params:
      # Side grasps of the glass columns the cue volume shows (docs/grasp.md "Glass columns"); the cylinders it
      # perceived go to the executor on perceived_objects. method: lenet + model_path grasp_lenet_cue runs the
      # paper's LeNet search on the cue; that model was trained on cue volumes from ring_m60 + ring_p60, so set
      # arm_executor.default_viewpoints to those two with it (docs/grasp.md).
      method: columns
      model_path: grasp_lenet_cue  # shipped: these volumes' options, camera and depths
      particles: 50
      iterations: 20
      min_score: 0.0
      max_grasps: 10
      workspace_min: [-0.20, -0.17, 0.0]
      workspace_max: [0.20, 0.17, 0.16]
      table_height_m: 0.0
      # Reachability: the approach heading within 1 rad of the direction from the base (world xy) to the grasp.
      # Measured (2026-12-13) with plan_tray_pick from the 'right' viewpoint on scene_a's cups, side grasps
      # turned about the cup: the near wine cup picks up to 90-100 deg, the far short cup up to 70 deg; 1.0 rad
      # (57 deg) leaves a margin below 70 deg.
      approach_origin_xy: [0.0, -0.72]
      max_approach_azimuth_rad: 1.0
      dlv_normalisation: eq3
  - package: glassloc_ros
    executable: arm_executor
    params_files: [../arm_executor.yaml]
    params:
      use_sim_time: true           # waits on the bridge's /clock: a slow CPU slows the simulation, not the checks
      # What a pick goal naming no viewpoints captures from: the ring's two ends, 120 degrees apart, and the view
      # nearest its middle (the cue separates glass from free space where the views' rays cross; the third view
      # contradicts the streaks the ends' rays leave behind the glass; config/viewpoints.yaml, docs/dlv.md).
      default_viewpoints: [ring_m60, ring_m12, ring_p60]
      # Moves between viewpoints keep the arm out of the workspace up to 20 cm above the table (the tallest test
      # glass is 19 cm): the direct path from one ring end to the other sweeps the glassware over.
      viewpoint_keepout: [-0.20, -0.17, 0.0, 0.20, 0.17, 0.20]
      velocity_scale: 1.0
      # What the grasp detector perceived (its glass columns, published with every detection); nothing from the
      # simulator's ground truth.
      object_poses_topic: perceived_objects
      object_poses_max_age_s: 600.0
      object_poses_required: false  # before the first detection: no objects known
      base_pose_source: parameter
      T_world_base: [0.0, -0.72, -0.73, 0.0, 0.0, 0.7071067811865475, 0.7071067811865476]
      capture_timeout_s: 300.0
      build_timeout_s: 600.0
      detect_timeout_s: 600.0
