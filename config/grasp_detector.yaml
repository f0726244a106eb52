# Grasp detector (GlassLoc Algorithm 1 steps 2-6). Paper values: 100 particles x 100 iterations, diffusion
# covariance 1e-4 m^2 / 0.03 rad^2, cuboid 0.10 x 0.10 x 0.06 m at 100 x 100 x 60 points (see docs/grasp.md for
# how the axes are assigned), features resized to 100 x 100. The shipped model (if any) uses the "fast" features:
# the same cuboid sampled at 2 mm (50 x 30 x 50 points, the DLV's default voxel) and 50 x 50 images.
# Cuboid parameters all 0 = take them from the model's .json; explicit values must match it.
grasp_detector:
  ros__parameters:
    # <stem>.pt (+ .json) from GraspClassifier.save; "" = the shipped default (grasp_lenet); a bare name = that
    # shipped model (grasp_lenet, grasp_lenet_cue); "none" = no model
    model_path: ""
    # lenet: the paper's LeNet + particle search (needs the model); columns: side grasps of the glass columns of a
    # "no depth fits" cue volume (dlv_builder fusion nofit), no model; needs table_height_m and approach_origin_xy
    method: lenet
    objects_topic: perceived_objects # columns: their bounding cylinders (MarkerArray, world) after each detection
    device: cpu                    # torch device for features and the LeNet (cpu, cuda, cuda:0, ...)
    volume_topic: depth_likelihood_volume
    grasps_topic: grasps
    markers_topic: grasp_markers
    cuboid_size_m: [0.0, 0.0, 0.0] # along grasp x (approach), y, z (closing); paper [0.10, 0.06, 0.10]; 0 = model's
    cuboid_points: [0, 0, 0]       # paper [100, 60, 100]; 0 = the model's
    image_size: 0                  # paper 100; 0 = the model's
    particles: 100
    iterations: 100
    # Convergence criterion: stop once the mean of the best max_grasps scores rose by <= converge_eps over the last
    # converge_patience iterations (0 = run all iterations, the paper's fixed count). 5 measured: at the demo's
    # 50 x 20 it halves the LeNet evaluations with no loss of geometric success on held-out scenes (docs/grasp.md
    # "Speed").
    converge_patience: 5
    converge_eps: 1.0e-3
    sigma_t2: 1.0e-4               # translation diffusion covariance (m^2)
    sigma_r2: 0.03                 # rotation diffusion covariance (rad^2)
    sampler: mixed                 # uniform (paper) | seeded (GPG-like) | mixed (half each)
    workspace_min: [0.0, 0.0, 0.0] # grasp centres must lie in this world box; min == max: the volume's bounds
    workspace_max: [0.0, 0.0, 0.0]
    table_height_m: .nan           # world z of the table top; .nan = no table-collision check
    max_approach_elevation_rad: .nan # bound on |angle between approach and horizontal|; .nan = any approach
    # Reachability: keep grasps whose approach heading (grasp x on world xy) is within max_approach_azimuth_rad
    # of the direction from approach_origin_xy (world x, y of the robot base, m) to the grasp centre, i.e. the
    # gripper points away from the robot (near-vertical approaches pass). Off unless both are set: [] / <= 0.
    approach_origin_xy: []
    max_approach_azimuth_rad: 0.0
    # With a table: the gripper must also clear it this far back along the approach, where the executor's
    # straight approach starts (arm executor pre-grasp, 0.10 m); 0.0 = only the grasp pose is checked.
    approach_clearance_m: 0.10
    dlv_normalisation: eq3         # must equal dlv_builder's normalisation; warns when the model's differs ("" = off)
    seed: 1234
    max_grasps: 10
    min_score: 0.5
    nms_translation_m: 0.02
    nms_angle_rad: 0.5
    chunk: 128                     # grasps per grid_sample call (>= particles: one call per iteration); memory
                                   # ~12 bytes x cuboid points x chunk (0.1 GB fast features, 0.9 GB paper size)
    torch_threads: 0               # torch CPU threads; 0 = torch default (cores); 1 wins on an oversubscribed CPU
