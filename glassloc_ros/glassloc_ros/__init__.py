"""GlassLoc ROS: grasping transparent objects from multi-view light fields (ROS-free core + nodes)."""

import os

# OpenMP worker threads (torch's bundled libgomp, and the system libgomp that numba's parallel kernels use) spin
# for milliseconds after every parallel region by default. On a 2-core machine the spinning pool takes a core from
# the next stage (ducc0's FFT threads, the other pool): one DLV viewpoint took 1.77-1.93 s with the default and
# 1.44-1.55 s with PASSIVE (docs/dlv.md, Speed). Only a default (a user's OMP_WAIT_POLICY wins), and it must be set
# before libgomp loads, i.e. before `import torch`: importing glassloc_ros first does that.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
