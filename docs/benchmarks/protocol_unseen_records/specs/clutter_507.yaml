name: clutter_507
objects:
- name: tall_cup
  pose:
    position:
    - -0.14664609456019365
    - -0.09311660826320224
    - 0.00010195340116245168
    quaternion_xyzw:
    - 1.735029653366547e-05
    - -3.332928706919326e-05
    - 0.9999328210390687
    - -0.011591030884944738
  id: 1
- name: wine_cup
  pose:
    position:
    - 0.020503952051026293
    - -0.07784397310056569
    - 0.00010018272518614712
    quaternion_xyzw:
    - -1.718512110757628e-06
    - 2.065802046334879e-06
    - -0.28792322914030233
    - 0.9576534937618095
  id: 2
- name: short_cup
  pose:
    position:
    - 0.09831469233585445
    - -0.07093307877334527
    - 0.00010211002810486206
    quaternion_xyzw:
    - -3.40218395562581e-05
    - 2.9602116606173494e-05
    - 0.9705387551977853
    - -0.24094506142555097
  id: 3
- name: toothbrush_holder
  pose:
    position:
    - 0.07626486610405929
    - 0.10614102223441844
    - 0.0001022025170274673
    quaternion_xyzw:
    - 2.097680275997877e-06
    - -3.6689711737881265e-05
    - -0.5473421356955375
    - 0.8369089467449328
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
  texture_seed: 507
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
seed: 507
viewpoints: []
spec_version: 1
