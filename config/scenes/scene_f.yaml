name: scene_f
objects:
- name: short_cup
  pose:
    position:
    - 0.14743821178542363
    - -0.09678567859654176
    - 0.00010150914456859999
    quaternion_xyzw:
    - 1.3879105292343855e-05
    - 2.9112174504646754e-05
    - 0.1268512151677683
    - 0.9919217550645375
  id: 1
- name: toothbrush_holder
  pose:
    position:
    - 0.002011303227252207
    - -0.02485465112220801
    - 0.00010002769949482484
    quaternion_xyzw:
    - -1.8577664036401755e-07
    - 4.229712033935667e-07
    - 0.34524582860390046
    - 0.9385122896538931
  id: 2
- name: tall_cup
  pose:
    position:
    - -0.08819880463588947
    - 0.09201067317243367
    - 0.00010203609413397471
    quaternion_xyzw:
    - -3.6957679970550405e-05
    - -1.2989657381605117e-05
    - -0.6243928034468833
    - 0.781110507847091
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
  texture_seed: 105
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
seed: 105
viewpoints: []
spec_version: 1
