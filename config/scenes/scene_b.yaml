name: scene_b
objects:
- name: tall_cup
  pose:
    position:
    - -0.04218202875862605
    - 0.06834966473945453
    - 0.00010177257256676654
    quaternion_xyzw:
    - -1.2134139841312359e-05
    - 3.186091079236933e-05
    - 0.9706326683068834
    - 0.2405664607818487
  id: 1
- name: toothbrush_holder
  pose:
    position:
    - 0.027383251248660024
    - -0.0493613356630072
    - 0.00010111768490639566
    quaternion_xyzw:
    - -8.788636685079453e-06
    - 1.642802308248495e-05
    - 0.9169172756559975
    - 0.3990773224031449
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
  texture_seed: 101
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
seed: 101
viewpoints: []
spec_version: 1
