name: scene_c
objects:
- name: spoon
  pose:
    position:
    - 0.025906484116358888
    - 0.07769114951707658
    - -0.004386409092276793
    quaternion_xyzw:
    - -0.006207309079212402
    - -0.05268323055967506
    - -0.11306114564459341
    - 0.9921709146499526
  id: 1
- name: wine_cup
  pose:
    position:
    - -0.06082213229025668
    - 0.04437518656920472
    - 0.00010083460291947905
    quaternion_xyzw:
    - -1.208292071774018e-05
    - -2.184780619964626e-06
    - 0.9423133557369074
    - 0.3347320412644693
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
  texture: wood
  texture_seed: 102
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
  environment: 0.6
  area_light_radiance: 6.0
  area_light_size: 0.6
  area_light_position:
  - 0.2
  - -0.3
  - 1.4
seed: 102
viewpoints: []
spec_version: 1
