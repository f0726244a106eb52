name: clutter_501
objects:
- name: toothbrush_holder
  pose:
    position:
    - 0.10839569940764839
    - 0.11841254789092846
    - 0.00010071375460785526
    quaternion_xyzw:
    - -1.0025223265395897e-05
    - 6.413432343447644e-06
    - -0.8029114895800629
    - 0.596098263509203
  id: 1
- name: spoon
  pose:
    position:
    - -0.1278988610142263
    - 0.07898653111786025
    - -0.004386405616218105
    quaternion_xyzw:
    - 0.0116925010767113
    - -0.0517434164716291
    - 0.21487535386220905
    - 0.9751997162494487
  id: 2
- name: short_cup
  pose:
    position:
    - -0.012091368352402477
    - 0.0838879054403022
    - 0.00010001306995908467
    quaternion_xyzw:
    - 5.935975070489212e-08
    - 2.7292830713629755e-07
    - 0.7719309412484455
    - 0.6357063960219458
  id: 3
- name: tall_cup
  pose:
    position:
    - -0.05602220594667661
    - -0.026870236335095218
    - 0.00010149807952078232
    quaternion_xyzw:
    - -2.5187213121306357e-06
    - -2.8698911718302426e-05
    - 0.928099076243261
    - 0.37233332357772403
  id: 4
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
  texture_seed: 501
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
seed: 501
viewpoints: []
spec_version: 1
