name: scene_h
objects:
- name: spoon
  pose:
    position:
    - -0.006792073284508321
    - 0.0005772703784217006
    - -0.004386406206197344
    quaternion_xyzw:
    - 0.05000458460253903
    - 0.01770843524372118
    - 0.9424297267745425
    - -0.3301699000993392
  id: 1
- name: wine_cup
  pose:
    position:
    - -0.127040116107564
    - -0.020255187685551814
    - 0.00010014952295952237
    quaternion_xyzw:
    - 1.334761213280776e-06
    - -1.7478569132574412e-06
    - 0.6211663605627827
    - 0.7836787304121189
  id: 2
- name: tall_cup
  pose:
    position:
    - 0.14688488733225522
    - -0.07987867500100704
    - 0.00010207226224323161
    quaternion_xyzw:
    - -6.347407176516133e-06
    - 3.9366519273147155e-05
    - 0.9974797199592585
    - 0.07095214358979438
  id: 3
- name: short_cup
  pose:
    position:
    - -0.08370543261243651
    - -0.11003464840140871
    - 0.00010041039993964346
    quaternion_xyzw:
    - -8.699945242564374e-06
    - -1.146702358563212e-06
    - -0.6374700626581696
    - 0.7704751255800446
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
  texture_seed: 107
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
seed: 107
viewpoints: []
spec_version: 1
