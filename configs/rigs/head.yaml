# head: an expressive animatronic head on Robotis XL330s (5 V, light, quick).
# Neck pan and tilt (two servos, a 2-DOF neck as two bones, one of length 0), a jaw, an eye
# mechanism with one pan and one tilt servo linked to both eyes, two brows and an upper lip.
# Face parts branch off the head bone with `attach` (a point in the head's frame).
#
# Head frame at rest: tangent (x) up the head, normal (y) forward out of the face,
# binormal (z) to the puppet's left.
name: head
control_rate_hz: 100
on_stop: hold
bus: {port: /dev/ttyUSB0, baudrate: 1000000}
bones:
  - name: mount            # the neck post, fixed to the stand
    length: 0.04
    origin: [0, 0, 0]
    tangent: [0, 0, 1]
    normal: [1, 0, 0]
  - name: neck_pan         # zero length: the pan and tilt axes cross at one point
    parent: mount
    length: 0.0
    joint:
      name: neck_pan
      axis: tangent        # turns about the vertical; positive looks left
      range_deg: [-80, 80]
      max_speed_dps: 200
      max_accel_dps2: 800
      servo: {id: 1, model: XL330-M288, zero_ticks: 2048}
  - name: head
    parent: neck_pan
    length: 0.12
    joint:
      name: neck_tilt
      axis: binormal       # positive nods forward (up toward the face)
      range_deg: [-30, 35]
      max_speed_dps: 150
      max_accel_dps2: 600
      servo: {id: 2, model: XL330-M288, zero_ticks: 2048}
  - name: jaw
    parent: head
    attach: [0.02, 0.03, 0]  # the hinge sits low and a little forward in the head
    rest_deg: {binormal: 90} # the jaw bone points forward; its normal points down
    length: 0.07
    joint:
      name: jaw
      axis: binormal       # positive opens (turns the jaw's tip down)
      range_deg: [0, 30]
      max_speed_dps: 400   # speech wants a quick, light jaw
      max_accel_dps2: 10000
      servo: {id: 3, model: XL330-M288, zero_ticks: 2048}
  - name: eyes             # zero length: the pan servo's linkage pivot between the eyes
    parent: head
    attach: [0.07, 0.05, 0]
    rest_deg: {binormal: 90}
    length: 0.0
    joint:
      name: eyes_pan
      axis: [0, -1, 0]     # minus the eyes' normal (which points down) = up: positive looks left
      range_deg: [-35, 35]
      max_speed_dps: 600   # saccades are fast
      max_accel_dps2: 12000
      servo: {id: 4, model: XL330-M077, zero_ticks: 2048}
  - name: gaze
    parent: eyes
    length: 0.02
    joint:
      name: eyes_tilt
      axis: [0, 0, -1]     # positive looks up
      range_deg: [-25, 25]
      max_speed_dps: 600
      max_accel_dps2: 12000
      servo: {id: 5, model: XL330-M077, zero_ticks: 2048}
  - name: brow_l
    parent: head
    attach: [0.09, 0.05, 0.025]
    rest_deg: {normal: -90}  # the brow runs out to the left; its binormal points down
    length: 0.025
    joint:
      name: brow_l
      axis: normal         # positive raises the brow's outer end
      range_deg: [-30, 30]
      max_speed_dps: 300
      max_accel_dps2: 6000
      servo: {id: 6, model: XL330-M077, zero_ticks: 2048}
  - name: brow_r
    parent: head
    attach: [0.09, 0.05, -0.025]
    rest_deg: {normal: 90}   # out to the right; its binormal points up
    length: 0.025
    joint:
      name: brow_r
      axis: [0, -1, 0]     # mirrored so positive raises the outer end here too
      range_deg: [-30, 30]
      max_speed_dps: 300
      max_accel_dps2: 6000
      servo: {id: 7, model: XL330-M077, zero_ticks: 2048}
  - name: upper_lip        # last, so the other joints keep their indices; it carries only the upper lip's cage
    parent: head
    attach: [0.028, 0.05, 0]  # behind the upper lip, under the nose
    rest_deg: {binormal: 90}  # points forward like the jaw; its normal points down
    length: 0.02
    joint:
      name: lip
      axis: [0, 0, -1]     # minus the jaw's hinge axis: positive curls the upper lip up (a sneer)
      range_deg: [-10, 25]
      max_speed_dps: 300
      max_accel_dps2: 6000
      servo: {id: 8, model: XL330-M077, zero_ticks: 2048}
# The shell is sculpted from primitives on the bones (skin_preview/sculpt.py): each part sits in its
# bone's frame (x along the bone, y its normal, z its binormal), metres; parts closer than blend_m melt
# together; `carve` cuts the mouth. The weights are each part's share of the surface, so the jaw's parts
# carry the chin, the brows' parts the brows.
#   head frame: x up, y forward, z left      jaw, eyes, gaze: x forward, y down, z left
#   brow_l: x out to the left, y forward, z down      brow_r: x out to the right, y forward, z up
shell:
  generate: sculpt
  blend_m: 0.012             # the big forms melt over ~1 cm; eyes, lids, brows, mouth have their own, crisper
  cell_m: 0.0025
  parts:
    - {bone: mount, shape: capsule, radius_m: 0.024, offset_m: [-0.01, 0, 0], to_m: [0.04, 0, 0]}      # neck
    - {bone: head, shape: capsule, radius_m: 0.025, offset_m: [0.0, -0.008, 0], to_m: [0.04, -0.01, 0]}
    - {bone: head, shape: ellipsoid, radii_m: [0.057, 0.056, 0.054], offset_m: [0.090, -0.006, 0]}  # cranium
    - {bone: head, shape: ellipsoid, radii_m: [0.030, 0.038, 0.048], offset_m: [0.045, 0.016, 0]}   # cheeks, upper lip
    - {bone: head, shape: cone, radius_m: 0.006, end_radius_m: 0.010, offset_m: [0.066, 0.052, 0], to_m: [0.053, 0.066, 0], blend_m: 0.005}  # nose
    - {bone: head, shape: ellipsoid, radii_m: [0.020, 0.011, 0.007], offset_m: [0.080, -0.010, 0.051], blend_m: 0.005}  # ears
    - {bone: head, shape: ellipsoid, radii_m: [0.020, 0.011, 0.007], offset_m: [0.080, -0.010, -0.051], blend_m: 0.005}
    - {bone: jaw, shape: ellipsoid, radii_m: [0.024, 0.016, 0.040], offset_m: [0.000, 0.012, 0]}   # jaw
    - {bone: jaw, shape: ellipsoid, radii_m: [0.010, 0.010, 0.016], offset_m: [0.020, 0.018, 0], blend_m: 0.006}  # chin
    - {bone: head, shape: ellipsoid, radii_m: [0.004, 0.016, 0.021], offset_m: [0.021, 0.062, 0], carve: true, blend_m: 0.002}  # mouth
    - {bone: head, shape: sphere, radius_m: 0.019, offset_m: [0.070, 0.048, 0.023], carve: true, blend_m: 0.003}   # eye sockets
    - {bone: head, shape: sphere, radius_m: 0.019, offset_m: [0.070, 0.048, -0.023], carve: true, blend_m: 0.003}
    - {bone: gaze, shape: sphere, radius_m: 0.0155, offset_m: [-0.002, 0, 0.023], blend_m: 0.0015}     # eyeballs
    - {bone: gaze, shape: sphere, radius_m: 0.0155, offset_m: [-0.002, 0, -0.023], blend_m: 0.0015}
    - {bone: gaze, shape: sphere, radius_m: 0.006, offset_m: [0.0115, 0, 0.023], blend_m: 0.0015}    # corneas: show the gaze
    - {bone: gaze, shape: sphere, radius_m: 0.006, offset_m: [0.0115, 0, -0.023], blend_m: 0.0015}
    - {bone: head, shape: ellipsoid, radii_m: [0.008, 0.0165, 0.0175], offset_m: [0.087, 0.044, 0.023], blend_m: 0.002}  # upper lids (fixed)
    - {bone: head, shape: ellipsoid, radii_m: [0.008, 0.0165, 0.0175], offset_m: [0.087, 0.044, -0.023], blend_m: 0.002}
    - {bone: brow_l, shape: capsule, radius_m: 0.0032, offset_m: [-0.006, 0.0, -0.006], to_m: [0.014, -0.004, -0.006], blend_m: 0.004}
    - {bone: brow_r, shape: capsule, radius_m: 0.0032, offset_m: [-0.006, 0.0, 0.006], to_m: [0.014, -0.004, 0.006], blend_m: 0.004}
# The lips are soft parts: two cages (made by make_head_lips_cage.py), one round the lower lip and chin, one round
# the upper lip, meeting along the mouth, carry the shell inside them by mean-value coordinates. Opening the jaw
# then stretches the lips smoothly from the chin to the corners instead of along the seam between the jaw's and
# the head's weights (at 30 deg: no face triangle past 1.3x, against 8 % of them without the cages).
cages:
  lower_lip:
    mesh: head_lower_lip_cage.obj
    part: inside                  # every shell vertex inside the cage
    falloff_m: 0.003              # fully caged from 3 mm inside its surface
    default: {bone: jaw}          # the ring under the chin and the middle of the lower lip follow the jaw
    vertices:
      6,9: {bones: {head: 0.5, jaw: 0.5}}    # the mouth's right corner: half with the head, half with the jaw
      8,11: {bones: {head: 0.5, jaw: 0.5}}   # the left corner
  upper_lip:
    mesh: head_upper_lip_cage.obj
    falloff_m: 0.003
    default: {bone: head}         # the ring under the nose stays with the head
    vertices:
      1,4: {bone: upper_lip}                 # the upper lip's middle, along the mouth, rides on the lip servo
      0,3: {bones: {head: 0.4, jaw: 0.4, upper_lip: 0.2}}  # the corners: mostly as the lower cage's, a little lip
      2,5: {bones: {head: 0.4, jaw: 0.4, upper_lip: 0.2}}
