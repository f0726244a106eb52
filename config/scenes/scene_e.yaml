name: scene_e
objects:
- name: wine_cup
  pose:
    position:
    - 0.057644450637250606
    - -0.0681386852028452
    - 0.00010025484796926244
    quaternion_xyzw:
    - 3.686380916680845e-06
    - 7.000523870106496e-07
    - 0.8531733603215012
    - 0.5216274697747795
  id: 1
- name: tall_cup
  pose:
    position:
    - -0.11237564345811013
    - -0.029986855814294163
    - 0.00010179131060672453
    quaternion_xyzw:
    - -2.7127068492290266e-05
    - 2.1245257258694545e-05
    - -0.7722435301316936
    - 0.635326631727729
  id: 2
- name: spoon
  pose:
    position:
    - 0.011615514156916478
    - 0.06139613567417493
    - -0.004386406392077699
    quaternion_xyzw:
    - -0.002787894950317459
    - -0.05297409918826682
    - -0.05039272735133136
    - 0.9973196806877082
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
  texture: wood
  texture_seed: 104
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
seed: 104
viewpoints: []
spec_version: 1
