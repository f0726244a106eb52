name: scene_d
objects:
- name: short_cup
  pose:
    position:
    - -0.08269732434351879
    - -0.07632033658517086
    - 0.00010134111648389286
    quaternion_xyzw:
    - 2.1916811551735337e-05
    - 1.8469041469385555e-05
    - 0.9474748794796387
    - -0.3198301923421113
  id: 1
- name: toothbrush_holder
  pose:
    position:
    - 0.10805496532105459
    - 0.08581161379056634
    - 0.00010219527311248274
    quaternion_xyzw:
    - -5.009338569030173e-06
    - -3.626524519017655e-05
    - -0.6151416736823918
    - 0.7884165903625852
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
  texture_seed: 103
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
seed: 103
viewpoints: []
spec_version: 1
