# One plenoptic capture decoded into a grid of sub-aperture views, with the camera model and pose needed to
# triangulate it. All views share one orientation; view (s, t) sits at offset ((t - c) * baseline_m,
# (s - c) * baseline_m, 0) from the centre view in the centre optical frame, c = (grid - 1) / 2.

# stamp: the camera trigger instant; frame_id: the centre-view optical frame (x right, y down, z forward).
std_msgs/Header header
# Frame that camera_pose is expressed in (e.g. "world" or "base_link").
string world_frame_id
# T_world_cam: pose of the centre-view optical frame in world_frame_id (metres, unit quaternion).
geometry_msgs/Pose camera_pose

# Centre-view pinhole intrinsics (pixels), for the views as stored (after margin crop).
float64 fx
float64 fy
float64 cx
float64 cy
# Sub-aperture grid (rows = s, cols = t) of the views below.
uint16 grid_rows
uint16 grid_cols
# Spacing of adjacent sub-aperture centres (metres).
float64 baseline_m
# Depth (metres, along the optical axis) at which all sub-apertures see a point at the same pixel (zero
# disparity; a microlens camera's focal plane). The disparity per view step at depth Z is
# fx * baseline_m * (1/focal_plane_depth_m - 1/Z) pixels.
float64 focal_plane_depth_m

# grid_rows * grid_cols views, row-major: index = s * grid_cols + t. All the same size and encoding
# (rgb8, rgb16 or 32FC3; linear RGB).
sensor_msgs/Image[] views

# Identifier of this capture (unique per driver run), e.g. the .lfp file stem.
string capture_id
# Where the driver saved the original .lfp (empty when none, e.g. a simulated light field).
string lfp_path
# The original .lfp bytes, when the driver was asked to include them (empty otherwise).
uint8[] lfp_data
