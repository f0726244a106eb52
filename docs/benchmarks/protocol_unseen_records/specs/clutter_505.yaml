name: clutter_505
objects:
- name: tall_cup
  pose:
    position:
    - 0.08379038970901531
    - 0.002430083119809672
    - 0.00010110437321998581
    quaternion_xyzw:
    - 8.390048709265987e-06
    - 1.9529142334383736e-05
    - -0.599063405270941
    - 0.8007015898656652
  id: 1
- name: wine_cup
  pose:
    position:
    - -0.12651155977398754
    - -0.04136687274610169
    - 0.0001018398504314766
    quaternion_xyzw:
    - -1.3247245937471438e-05
    - -2.360602306663773e-05
    - 0.8864971282364651
    - 0.4627340930769706
  id: 2
- name: toothbrush_holder
  pose:
    position:
    - 0.09079045785399475
    - 0.11394552706084937
    - 0.0001004785084954803
    quaternion_xyzw:
    - -6.204975635333735e-06
    - -5.020745699204613e-06
    - 0.034005099161124035
    - 0.9994216593447095
  id: 3
- name: short_cup
  pose:
    position:
    - 0.02234461288578594
    - -0.06419606332014968
    - 0.00010047002498502302
    quaternion_xyzw:
    - -1.0359573990070019e-08
    - 1.0043573972565696e-05
    - 0.4653617502444797
    - 0.8851205800954586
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
  texture_seed: 505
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
seed: 505
viewpoints: []
spec_version: 1
