# Named capture viewpoints of the wrist light-field camera (base_link, metres): the centre-view optical frame
# sits at `eye` and looks at `target`. GlassLoc uses two viewpoints per pick; left/right/centre look down at
# (0.80, 0, 0.74) from about 0.5 m (the camera's focal plane), 0.16 m apart (about 18 degrees).
# ring_*: a wider ring for the "no depth fits" cue (docs/studies/dlv_cue.md): 0.5 m from the table centre 3 cm above
# the top (0.72, 0, 0.76), 45 degrees down, at azimuths -60 .. +60 degrees (0 = from the robot's side, + = towards
# base_link +y). ring_m60 + ring_p60 are two viewpoints 120 degrees apart; all six are the six-view ring; the
# simulated graph captures from ring_m60, ring_m12, ring_p60 (config/launch/sim_graph.yaml).
/**:
  ros__parameters:
    viewpoints:
      names: [left, right, centre, ring_m60, ring_m36, ring_m12, ring_p12, ring_p36, ring_p60]
      default: [left, right]
      left: {eye: [0.62, 0.08, 1.18], target: [0.80, 0.0, 0.74]}
      right: {eye: [0.62, -0.08, 1.18], target: [0.80, 0.0, 0.74]}
      centre: {eye: [0.70, 0.0, 1.22], target: [0.80, 0.0, 0.74]}
      ring_m60: {eye: [0.543, -0.306, 1.114], target: [0.72, 0.0, 0.76]}
      ring_m36: {eye: [0.434, -0.208, 1.114], target: [0.72, 0.0, 0.76]}
      ring_m12: {eye: [0.374, -0.074, 1.114], target: [0.72, 0.0, 0.76]}
      ring_p12: {eye: [0.374, 0.074, 1.114], target: [0.72, 0.0, 0.76]}
      ring_p36: {eye: [0.434, 0.208, 1.114], target: [0.72, 0.0, 0.76]}
      ring_p60: {eye: [0.543, 0.306, 1.114], target: [0.72, 0.0, 0.76]}
