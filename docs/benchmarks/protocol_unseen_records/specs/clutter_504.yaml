name: clutter_504
objects:
- name: spoon
  pose:
    position:
    - 0.12129555680941065
    - 0.1096977454634888
    - -0.004386405817811623
    quaternion_xyzw:
    - 0.052499044792991605
    - -0.007611090011259606
    - 0.9889299037680502
    - 0.13857693544735022
  id: 1
- name: tall_cup
  pose:
    position:
    - 0.07979238805809569
    - 0.03841185556578618
    - 0.00010201523685183546
    quaternion_xyzw:
    - 2.3075542595336847e-05
    - -3.1135839390462396e-05
    - -0.05134143833388543
    - 0.998681157931743
  id: 2
- name: wine_cup
  pose:
    position:
    - -0.09487502687073146
    - 0.07504485644555178
    - 0.00010001680752616537
    quaternion_xyzw:
    - -3.648570778188291e-09
    - 2.4729022553001335e-07
    - -0.5719246881321782
    - 0.8203061325534813
  id: 3
- name: toothbrush_holder
  pose:
    position:
    - 0.004633479897881534
    - 0.019132287144426056
    - 0.00010133067716847966
    quaternion_xyzw:
    - -1.2873834071185421e-05
    - -1.808607489199746e-05
    - -0.17149165602507496
    - 0.9851855720730668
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
  texture_seed: 504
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
seed: 504
viewpoints: []
spec_version: 1
