# Named capture viewpoints of the wrist light-field camera (base_link, metres): the centre-view optical frame
# sits at `eye` and looks at `target`. GlassLoc uses two viewpoints per pick; these look down at the workspace
# centre (0.80, 0, 0.74) from about 0.5 m (the camera's focal plane), 0.16 m apart.
/**:
  ros__parameters:
    viewpoints:
      names: [left, right, centre]
      default: [left, right]
      left: {eye: [0.62, 0.08, 1.18], target: [0.80, 0.0, 0.74]}
      right: {eye: [0.62, -0.08, 1.18], target: [0.80, 0.0, 0.74]}
      centre: {eye: [0.70, 0.0, 1.22], target: [0.80, 0.0, 0.74]}
