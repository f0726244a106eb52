# The multi-view Depth Likelihood Volume (GlassLoc eq. 1) on a regular world-frame grid.

# stamp: the newest light field used; frame_id: the world frame the grid is defined in.
std_msgs/Header header
# Pose of the grid in frame_id: voxel (0, 0, 0) centre at origin.position, grid axes along origin's rotation.
geometry_msgs/Pose origin
# Edge length of a cubic voxel (metres).
float64 voxel_size_m
# Number of voxels along the grid's x, y, z axes.
uint32 size_x
uint32 size_y
uint32 size_z
# size_x * size_y * size_z likelihoods, C order over (x, y, z): index = (ix * size_y + iy) * size_z + iz.
# A voxel that no viewpoint sees is 0.
float32[] data
# capture_id of every light field fused, in order.
string[] capture_ids
# Whether reflection suppression (GlassLoc eqs. 4-6) was applied, and its variance threshold tau.
bool reflection_suppressed
float64 tau
# The normalisation f(s) of eq. 3 each viewpoint's cost was mapped with (dlv_builder parameter `normalisation`:
# "eq3" as printed, or "ray_distribution"); a grasp classifier only understands volumes like those it was trained
# on. "" = not stated (a producer that predates this field).
string normalisation
# The other build options that shape the likelihoods (dlv_builder parameters of the same names). A grasp detector
# warns when one differs from the volumes its model was trained on. "" / 0 = not stated.
# ray_range: "viewpoint" (each ray normalised over all of its viewpoint's depth hypotheses) or "workspace" (only
# over those inside the workspace box).
string ray_range
# cost_window_px: the odd square (pixels) each depth slice of the cost was averaged over before eq. 3; 1 = none.
uint32 cost_window_px
# fusion: "sum" (eq. 1 as written) or "mean" (the sum divided by the number of viewpoints that see the voxel).
string fusion
