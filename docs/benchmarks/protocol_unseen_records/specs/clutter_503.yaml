name: clutter_503
objects:
- name: toothbrush_holder
  pose:
    position:
    - 0.06160927194959794
    - 0.003472204035422905
    - 0.00010139646983245562
    quaternion_xyzw:
    - 4.11225678586421e-07
    - 2.3290621318115984e-05
    - 0.8526737622499926
    - 0.5224437334563609
  id: 1
- name: short_cup
  pose:
    position:
    - 0.12037027319914054
    - -0.08361732701187388
    - 0.00010150173995392576
    quaternion_xyzw:
    - 3.139604350933507e-05
    - 6.806187658574923e-06
    - -0.4109268202512247
    - 0.9116683318873053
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
  texture_seed: 503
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
seed: 503
viewpoints: []
spec_version: 1
