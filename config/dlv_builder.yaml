# Parameters of the dlv_builder node (GlassLoc eqs. 1-6); see docs/dlv.md.
dlv_builder:
  ros__parameters:
    # The workspace grid, in the frame the light-field poses are given in (the scene frame: table top z = 0).
    world_frame: world
    workspace_min: [-0.3, -0.3, -0.02]
    workspace_max: [0.3, 0.3, 0.28]
    voxel_size_m: 0.002
    # Depth hypotheses per viewpoint; depth_min_m/depth_max_m <= 0: span the depths of the workspace part that
    # the viewpoint sees (the box clipped by the image frustum).
    num_depths: 100
    depth_min_m: 0.0
    depth_max_m: 0.0
    depth_spacing: linear    # linear (uniform depth) | inverse (uniform disparity)
    # Ray difference T = (1 - w) colour + w gradient difference; reflect padding before the FFT (px).
    gradient_weight: 0.5
    pad_px: 8
    # Reflection suppression (eqs. 4-6).
    suppress_reflections: true
    tau: 1.0e-4
    saturation_level: 0.98
    high_likelihood_fraction: 0.5
    # "High likelihood" is high_likelihood_fraction x this quantile of the seen voxels' likelihood; 1.0 = the
    # volume's max (the default). The max is one voxel, often an artifact; 0.9999 is robust (docs/dlv.md).
    high_likelihood_quantile: 1.0
    # torch device (cpu | cuda | cuda:0 ...) and the memory the build may use (MiB).
    device: cpu
    memory_budget_mb: 4096
    max_buffered: 8
    # Along-ray likelihood: eq3 (as printed) | ray_distribution (each ray sums to 1; better on glass, docs/dlv.md).
    normalisation: eq3
    # Cost aggregation: mean of each depth slice of the cost over an odd square window (px) before eq. 3; 1 = none
    # (the paper, and what the shipped grasp model was trained on); 3 or 5 meet the plane test on rendered light
    # fields (docs/dlv.md).
    cost_window_px: 1
    # Which hypotheses eq. 3 normalises each pixel's ray over: viewpoint (all of the viewpoint's, the paper and what
    # the shipped grasp model was trained on) | workspace (only those where the ray is inside the workspace box,
    # all that fusion reads; the cost kernel skips the rest, about a quarter: faster, docs/dlv.md).
    ray_range: viewpoint
    # Sub-pixel shifts: chebyshev (exact phase shifts at a few nodes per view, interpolated within
    # shift_tolerance, an explicit bound) | exact (one phase shift per depth and view). kernel: auto (numba on
    # CPU, torch on CUDA) | numba | torch.
    shift_method: chebyshev
    shift_tolerance: 1.0e-3
    kernel: auto
    # Eq. 1 fusion: sum (the paper) | mean (divide by the viewpoints that see a voxel; an option) | nofit (an option:
    # the volume is the "no depth fits" cue instead of the DLV, best with cost_window_px 3 from the six ring_*
    # viewpoints of config/viewpoints.yaml; a grasp model trained on sum volumes does not read it;
    # docs/studies/dlv_cue.md).
    fusion: sum
    cue_min_views: 1         # nofit: voxels fewer viewpoints see are 0 (1 = all seen voxels)
    cue_static_edge_px: 0    # nofit: pixels this near an outline of world.yaml's table and tray count as unseen
    # Horizontal slices published as mono8 images on <volume_topic>/slice_xy_<i> (world heights, metres).
    slice_heights_m: [0.02, 0.06, 0.10, 0.14]
    light_field_topic: light_field
    volume_topic: depth_likelihood_volume
