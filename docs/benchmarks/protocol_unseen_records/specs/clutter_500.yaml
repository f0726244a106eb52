name: clutter_500
objects:
- name: short_cup
  pose:
    position:
    - -0.02664957630724034
    - -0.007674595855194266
    - 0.00010182015885271014
    quaternion_xyzw:
    - -7.589927035127533e-06
    - -3.818430376254653e-05
    - 0.8600002874962308
    - 0.5102935468833134
  id: 1
- name: spoon
  pose:
    position:
    - 0.09649174349146714
    - -0.04489952068060243
    - -0.004386406439135808
    quaternion_xyzw:
    - 0.021843255400757267
    - -0.04834154418339365
    - 0.41346417918207373
    - 0.908973783908401
  id: 2
- name: toothbrush_holder
  pose:
    position:
    - 0.041825178972961036
    - 0.1051115408671792
    - 0.00010106685118251306
    quaternion_xyzw:
    - 1.1712716022197507e-05
    - -1.3385455403830379e-05
    - 0.3440791698200799
    - 0.9389406395398842
  id: 3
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
  texture_seed: 500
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
seed: 500
viewpoints: []
spec_version: 1
