name: clutter_506
objects:
- name: short_cup
  pose:
    position:
    - -0.052719808394066446
    - 0.012371056678157365
    - 0.00010039483177705475
    quaternion_xyzw:
    - 6.300463554091383e-06
    - -5.62153310672369e-06
    - 0.3051459335065477
    - 0.9523056017860654
  id: 1
- name: wine_cup
  pose:
    position:
    - 0.007386230564262513
    - 0.118402240450443
    - 0.00010150009678104545
    quaternion_xyzw:
    - 2.0027270482299955e-05
    - -9.252173024433904e-06
    - 0.7409342563870538
    - 0.6715775660528497
  id: 2
- name: spoon
  pose:
    position:
    - 0.08889048678736171
    - -0.007485613314950128
    - -0.004386405478172147
    quaternion_xyzw:
    - 0.05137358508141761
    - -0.013223556736404891
    - 0.9684843155726072
    - 0.24335986274030497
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
  texture_seed: 506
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
seed: 506
viewpoints: []
spec_version: 1
