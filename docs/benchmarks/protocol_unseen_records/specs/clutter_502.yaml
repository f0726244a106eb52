name: clutter_502
objects:
- name: short_cup
  pose:
    position:
    - 0.09445635864285722
    - -0.008160907557559308
    - 0.00010058460902041106
    quaternion_xyzw:
    - 1.2015429950544357e-05
    - -3.4216154647427888e-06
    - 0.6591422617831596
    - 0.7520182701073843
  id: 1
- name: wine_cup
  pose:
    position:
    - -0.0005967697761541812
    - -0.10393746399798706
    - 0.00010178348728648681
    quaternion_xyzw:
    - -2.4964900840455213e-05
    - 8.042420619600245e-06
    - 0.9787162026297854
    - 0.20521840566091049
  id: 2
table:
  size_xy:
  - 1.2
  - 0.8
  height: 0.73
  pose:
    position:
    - 0.0
    - 0.0
    - 0.0
    quaternion_xyzw:
    - 0.0
    - 0.0
    - 0.0
    - 1.0
  texture: noise
  texture_seed: 502
  texture_resolution: 1024
tray:
  size:
  - 0.35
  - 0.25
  - 0.04
  pose:
    position:
    - 0.0
    - 0.32
    - 0.0
    quaternion_xyzw:
    - 0.0
    - 0.0
    - 0.0
    - 1.0
  enabled: true
lighting:
  environment: 0.9
  area_light_radiance: 4.0
  area_light_size: 0.6
  area_light_position:
  - -0.3
  - -0.2
  - 1.3
seed: 502
viewpoints: []
spec_version: 1
