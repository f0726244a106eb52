# Grasp detector (GlassLoc Algorithm 1 steps 2-6). Paper values: 100 particles x 100 iterations, diffusion
# covariance 1e-4 m^2 / 0.03 rad^2, cuboid 0.10 x 0.10 x 0.06 m at 100 x 100 x 60 points (see docs/grasp.md for
# how the axes are assigned), features resized to 100 x 100. The cuboid parameters must match the model's .json.
grasp_detector:
  ros__parameters:
    model_path: ""                 # <stem>.pt (+ <stem>.json) written by GraspClassifier.save
    device: cpu                    # torch device for features and the LeNet (cpu, cuda, cuda:0, ...)
    volume_topic: depth_likelihood_volume
    grasps_topic: grasps
    markers_topic: grasp_markers
    cuboid_size_m: [0.10, 0.06, 0.10]   # along grasp x (approach), y, z (closing)
    cuboid_points: [100, 60, 100]
    image_size: 100
    particles: 100
    iterations: 100
    sigma_t2: 1.0e-4               # translation diffusion covariance (m^2)
    sigma_r2: 0.03                 # rotation diffusion covariance (rad^2)
    sampler: mixed                 # uniform (paper) | seeded (GPG-like) | mixed (half each)
    workspace_min: [0.0, 0.0, 0.0] # grasp centres must lie in this world box; min == max: the volume's bounds
    workspace_max: [0.0, 0.0, 0.0]
    table_height_m: .nan           # world z of the table top; .nan = no table-collision check
    seed: 1234
    max_grasps: 10
    min_score: 0.5
    nms_translation_m: 0.02
    nms_angle_rad: 0.5
    chunk: 16                      # grasps per feature-extraction chunk (memory: ~30 MB each at paper size)
