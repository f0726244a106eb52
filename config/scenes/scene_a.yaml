name: scene_a
objects:
- name: wine_cup
  pose:
    position:
    - 0.02896596394809521
    - -0.05067348770553315
    - 0.00010086929929720503
    quaternion_xyzw:
    - -1.1700045586231878e-05
    - -5.1541756407842274e-06
    - 0.29844665214917476
    - 0.9544263175633271
  id: 1
- name: short_cup
  pose:
    position:
    - -0.1371159300877905
    - 0.11367567332849834
    - 0.00010263183411092459
    quaternion_xyzw:
    - 5.52300670439921e-05
    - -1.0664907889481437e-05
    - 0.7906861701809093
    - 0.6122216731875356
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
  texture_seed: 100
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
seed: 100
viewpoints: []
spec_version: 1
