name: scene_g
objects:
- name: wine_cup
  pose:
    position:
    - -0.1378797196420574
    - -0.09053129954398591
    - 0.00010042039042269758
    quaternion_xyzw:
    - -5.4951446829070615e-06
    - -2.8325172724218406e-06
    - 0.8892168015277852
    - -0.45748604333080567
  id: 1
- name: short_cup
  pose:
    position:
    - -0.010714583384338151
    - 0.1114679069564272
    - 0.0001006981609951098
    quaternion_xyzw:
    - -7.450195247611605e-06
    - -1.2928691369707761e-05
    - -0.5997939163643288
    - 0.8001545211205672
  id: 2
- name: toothbrush_holder
  pose:
    position:
    - -0.13342911260543616
    - 0.03262636563953999
    - 0.00010131892404255079
    quaternion_xyzw:
    - -1.8263884208577533e-05
    - -1.2257783591144175e-05
    - 0.9867703310308416
    - -0.162124376061901
  id: 3
- name: tall_cup
  pose:
    position:
    - -0.12942578681466596
    - 0.11402409431701568
    - 0.00010000000000000135
    quaternion_xyzw:
    - 1.1075083749495903e-17
    - 2.455158168637876e-17
    - 0.620477840491085
    - 0.7842239791408573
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
  texture: wood
  texture_seed: 106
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
seed: 106
viewpoints: []
spec_version: 1
