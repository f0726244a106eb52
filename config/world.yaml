# The robot's world, read by every node and tool that needs it (glassloc_ros.world.load_world).
# The world frame is the table frame: x along the table's long side, y away from the robot, table top at z = 0.
world:
  frame_id: world
  # base_link in the world frame: x, y, z (m), yaw about z (rad). The simulated Fetch stands here
  # (fetch_bridge, lytro_emulator); on a real robot it is the base-to-table calibration.
  base_xyz_yaw: [0.0, -0.72, -0.73, 1.5707963267948966]
  # The fixed table-top workspace: the box the DLV is built on and grasps are searched in. It covers the
  # table area the capture viewpoints see, up to 16 cm above the top, and stops short of the tray (y > 0.195).
  workspace_min: [-0.20, -0.17, -0.01]
  workspace_max: [0.20, 0.17, 0.16]
  # The fixed scene the capture viewpoints see besides the objects: the table top (centred on the world origin,
  # its top at z = 0) and the tray (centre of its bottom face, outer size x y wall height, floor and wall
  # thickness, yaw about z). The simulator's scene specs place the same table and tray; the DLV builder's
  # `cue_static_edge_px` option projects their outlines (docs/dlv.md).
  table_size_xy: [1.2, 0.8]
  tray_center_xyz: [0.0, 0.32, 0.0]
  tray_size_xyz: [0.35, 0.25, 0.04]
  tray_wall_m: 0.006
  tray_yaw: 0.0
