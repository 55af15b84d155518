# hero: a full-body walk-around-size hero puppet on a floor mount, 24 servos.
# Big joints (torso, neck, shoulders, elbows) on XM430s at 12 V; wrists and hands on XL430-W250s;
# the face on XL330s, run from the same bus (a 12 V to 5 V step-down feeds the XL330 branch).
#
# Torso frame at rest: tangent (x) up the spine, normal (y) forward, binormal (z) to the puppet's left.
# Arms hang down at rest; a shoulder's pitch swings the arm forward (positive), its roll lifts it
# out to the side (positive), then the upper-arm twist, the elbow (positive bends), the wrist twist,
# the wrist flex and a one-servo hand grip.
name: hero
control_rate_hz: 100
on_stop: hold
on_fault: stop
bus: {port: /dev/ttyUSB0, baudrate: 3000000}   # 24 servos at 100 Hz want more than 1 Mbit/s
bones:
  - name: pelvis           # on the mount post
    length: 0.10
    origin: [0, 0, 0.80]
    tangent: [0, 0, 1]
    normal: [1, 0, 0]
    mass_kg: 0.8
  - name: torso
    parent: pelvis
    length: 0.35
    mass_kg: 1.6
    joint: {name: torso_twist, axis: tangent, range_deg: [-60, 60], max_speed_dps: 90, max_accel_dps2: 300,
            servo: {id: 1, model: XM540-W270, zero_ticks: 2048}}
  # --- neck and head ---------------------------------------------------------------
  - name: neck             # zero length: pan and tilt axes cross
    parent: torso
    length: 0.0
    joint: {name: neck_pan, axis: tangent, range_deg: [-80, 80], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {id: 2, model: XM430-W210, zero_ticks: 2048}}
  - name: neck_upper
    parent: neck
    length: 0.08
    joint: {name: neck_tilt, axis: binormal, range_deg: [-30, 40], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {id: 3, model: XM430-W350, zero_ticks: 2048}}
  - name: head
    parent: neck_upper
    length: 0.20
    mass_kg: 0.9
    joint: {name: head_roll, axis: normal, range_deg: [-25, 25], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {id: 4, model: XM430-W210, zero_ticks: 2048}}
  - name: jaw
    parent: head
    attach: [0.03, 0.05, 0]
    rest_deg: {binormal: 90}   # points forward; its normal points down
    length: 0.09
    joint: {name: jaw, axis: binormal, range_deg: [0, 35], max_speed_dps: 360, max_accel_dps2: 4000,
            servo: {id: 5, model: XL330-M288, zero_ticks: 2048}}
  - name: eyes
    parent: head
    attach: [0.11, 0.08, 0]
    rest_deg: {binormal: 90}
    length: 0.0
    joint: {name: eyes_pan, axis: [0, -1, 0], range_deg: [-35, 35], max_speed_dps: 600, max_accel_dps2: 12000,
            servo: {id: 6, model: XL330-M077, zero_ticks: 2048}}
  - name: gaze
    parent: eyes
    length: 0.025
    joint: {name: eyes_tilt, axis: [0, 0, -1], range_deg: [-25, 25], max_speed_dps: 600, max_accel_dps2: 12000,
            servo: {id: 7, model: XL330-M077, zero_ticks: 2048}}
  - name: lids             # the lids pivot on the eyeballs' centre, like a real eye mechanism
    parent: head
    attach: [0.11, 0.08, 0]
    rest_deg: {binormal: 90}
    length: 0.03
    # positive closes (blink); 5 deg of room past open for the light lid's overshoot when it snaps open
    joint: {name: lids, axis: binormal, range_deg: [-5, 70], max_speed_dps: 900, max_accel_dps2: 20000,
            servo: {id: 8, model: XL330-M077, zero_ticks: 2048}}
  - name: brow_l
    parent: head
    attach: [0.15, 0.08, 0.03]
    rest_deg: {normal: -90}
    length: 0.03
    joint: {name: brow_l, axis: normal, range_deg: [-30, 30], max_speed_dps: 300, max_accel_dps2: 3000,
            servo: {id: 9, model: XL330-M077, zero_ticks: 2048}}
  - name: brow_r
    parent: head
    attach: [0.15, 0.08, -0.03]
    rest_deg: {normal: 90}
    length: 0.03
    joint: {name: brow_r, axis: [0, -1, 0], range_deg: [-30, 30], max_speed_dps: 300, max_accel_dps2: 3000,
            servo: {id: 10, model: XL330-M077, zero_ticks: 2048}}
  # --- left arm: the clavicle runs out to the left (its frame: x left, y forward, z down) ---
  - name: clavicle_l
    parent: torso
    attach: [0.30, 0, 0.04]
    rest_deg: {normal: -90}
    length: 0.16
  - name: shoulder_l       # zero length: pitch and roll axes cross; turns the arm to hang down
    parent: clavicle_l
    rest_deg: {normal: -90}
    length: 0.0
    joint: {name: shoulder_pitch_l, axis: binormal, range_deg: [-60, 160], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {id: 11, model: XM430-W350, zero_ticks: 2048}}
  - name: shoulder_roll_l
    parent: shoulder_l
    length: 0.0
    joint: {name: shoulder_roll_l, axis: normal, range_deg: [-10, 150], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {id: 12, model: XM430-W350, zero_ticks: 2048}}
  - name: upper_arm_l
    parent: shoulder_roll_l
    length: 0.28
    mass_kg: 0.35
    joint: {name: arm_twist_l, axis: tangent, range_deg: [-90, 90], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {id: 13, model: XM430-W210, zero_ticks: 2048}}
  - name: forearm_l
    parent: upper_arm_l
    length: 0.25
    mass_kg: 0.25
    joint: {name: elbow_l, axis: binormal, range_deg: [0, 140], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {id: 14, model: XM430-W210, zero_ticks: 2048}}
  - name: wrist_l          # zero length: twist, then flex
    parent: forearm_l
    length: 0.0
    joint: {name: wrist_twist_l, axis: tangent, range_deg: [-120, 120], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {id: 15, model: XL430-W250, zero_ticks: 2048}}
  - name: hand_l
    parent: wrist_l
    length: 0.10
    joint: {name: wrist_flex_l, axis: binormal, range_deg: [-60, 60], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {id: 16, model: XL430-W250, zero_ticks: 2048}}
  - name: fingers_l
    parent: hand_l
    length: 0.08
    joint: {name: grip_l, axis: binormal, range_deg: [0, 90], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {id: 17, model: XL430-W250, zero_ticks: 2048}}
  # --- right arm, mirrored: the clavicle runs out to the right (x right, y forward, z up) ---
  - name: clavicle_r
    parent: torso
    attach: [0.30, 0, -0.04]
    rest_deg: {normal: 90}
    length: 0.16
  - name: shoulder_r
    parent: clavicle_r
    rest_deg: {normal: 90}
    length: 0.0
    joint: {name: shoulder_pitch_r, axis: binormal, range_deg: [-60, 160], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {id: 18, model: XM430-W350, zero_ticks: 2048}}
  - name: shoulder_roll_r
    parent: shoulder_r
    length: 0.0
    joint: {name: shoulder_roll_r, axis: [0, -1, 0], range_deg: [-10, 150], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {id: 19, model: XM430-W350, zero_ticks: 2048}}
  - name: upper_arm_r
    parent: shoulder_roll_r
    length: 0.28
    mass_kg: 0.35
    joint: {name: arm_twist_r, axis: [-1, 0, 0], range_deg: [-90, 90], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {id: 20, model: XM430-W210, zero_ticks: 2048}}
  - name: forearm_r
    parent: upper_arm_r
    length: 0.25
    mass_kg: 0.25
    joint: {name: elbow_r, axis: binormal, range_deg: [0, 140], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {id: 21, model: XM430-W210, zero_ticks: 2048}}
  - name: wrist_r
    parent: forearm_r
    length: 0.0
    joint: {name: wrist_twist_r, axis: [-1, 0, 0], range_deg: [-120, 120], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {id: 22, model: XL430-W250, zero_ticks: 2048}}
  - name: hand_r
    parent: wrist_r
    length: 0.10
    joint: {name: wrist_flex_r, axis: binormal, range_deg: [-60, 60], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {id: 23, model: XL430-W250, zero_ticks: 2048}}
  - name: fingers_r
    parent: hand_r
    length: 0.08
    joint: {name: grip_r, axis: binormal, range_deg: [0, 90], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {id: 24, model: XL430-W250, zero_ticks: 2048}}
# The shell is sculpted from primitives on the bones (skin_preview/sculpt.py; the format is in head.yaml's
# comment): a robed figure with a face (jaw, eyes, lids, brows) and four-fingered hands with thumbs.
#   pelvis, torso, neck_upper, head: x up, y forward, z left    jaw, eyes, gaze, lids: x forward, y down, z left
#   brows: x out to the side, y forward       clavicles: x out to the side, y forward
#   arms and hands, hanging: x down, y forward
shell:
  generate: sculpt
  blend_m: 0.02             # the robe, belly and chest melt into one smooth torso; face and hands are crisper
  cell_m: 0.007
  parts:
    # The robe hangs from the torso and turns with it (the pelvis is the mount): one long form from the floor to
    # the chest, and the chest over it; stacked shorter parts melt with a groove at each seam, which shades as
    # a stripe across the torso.
    - {bone: torso, shape: ellipsoid, radii_m: [0.40, 0.112, 0.13], offset_m: [-0.07, 0.0, 0]}      # robe
    - {bone: torso, shape: ellipsoid, radii_m: [0.15, 0.105, 0.14], offset_m: [0.20, 0.01, 0]}      # chest
    - {bone: neck_upper, shape: capsule, radius_m: 0.042, offset_m: [-0.04, 0, 0], to_m: [0.07, 0.005, 0]}
    # The face: configs/rigs/head.yaml's, 1.6 times larger (the hero's jaw, eyes and brows sit where the head
    # rig's do, scaled so), with the hero's moving lids in place of the head's fixed ones.
    - {bone: head, shape: ellipsoid, radii_m: [0.091, 0.090, 0.086], offset_m: [0.144, -0.010, 0], blend_m: 0.018}   # cranium
    - {bone: head, shape: ellipsoid, radii_m: [0.048, 0.061, 0.077], offset_m: [0.072, 0.026, 0], blend_m: 0.018}    # cheeks, upper lip
    - {bone: head, shape: cone, radius_m: 0.0096, end_radius_m: 0.016, offset_m: [0.106, 0.083, 0], to_m: [0.085, 0.106, 0], blend_m: 0.008}  # nose
    - {bone: head, shape: ellipsoid, radii_m: [0.032, 0.018, 0.011], offset_m: [0.128, -0.016, 0.082], blend_m: 0.008}  # ears
    - {bone: head, shape: ellipsoid, radii_m: [0.032, 0.018, 0.011], offset_m: [0.128, -0.016, -0.082], blend_m: 0.008}
    - {bone: jaw, shape: ellipsoid, radii_m: [0.038, 0.026, 0.064], offset_m: [0.0, 0.019, 0], blend_m: 0.018}      # jaw
    - {bone: jaw, shape: ellipsoid, radii_m: [0.016, 0.016, 0.026], offset_m: [0.032, 0.029, 0], blend_m: 0.010}    # chin
    - {bone: head, shape: ellipsoid, radii_m: [0.0064, 0.038, 0.035], offset_m: [0.032, 0.102, 0], carve: true, blend_m: 0.004}  # mouth: cuts lips and jaw
    - {bone: head, shape: sphere, radius_m: 0.030, offset_m: [0.112, 0.077, 0.037], carve: true, blend_m: 0.005}   # eye sockets
    - {bone: head, shape: sphere, radius_m: 0.030, offset_m: [0.112, 0.077, -0.037], carve: true, blend_m: 0.005}
    - {bone: gaze, shape: sphere, radius_m: 0.025, offset_m: [-0.003, 0, 0.037], blend_m: 0.004}                  # eyeballs
    - {bone: gaze, shape: sphere, radius_m: 0.025, offset_m: [-0.003, 0, -0.037], blend_m: 0.004}
    - {bone: gaze, shape: sphere, radius_m: 0.0096, offset_m: [0.018, 0, 0.037], blend_m: 0.004}                  # corneas: show the gaze
    - {bone: gaze, shape: sphere, radius_m: 0.0096, offset_m: [0.018, 0, -0.037], blend_m: 0.004}
    - {bone: lids, shape: ellipsoid, radii_m: [0.0264, 0.0144, 0.028], offset_m: [-0.0064, -0.0176, 0.037], blend_m: 0.004}   # upper lids
    - {bone: lids, shape: ellipsoid, radii_m: [0.0264, 0.0144, 0.028], offset_m: [-0.0064, -0.0176, -0.037], blend_m: 0.004}
    - {bone: brow_l, shape: capsule, radius_m: 0.0065, offset_m: [-0.016, 0.0, -0.011], to_m: [0.021, -0.0064, -0.011], blend_m: 0.008}
    - {bone: brow_r, shape: capsule, radius_m: 0.0065, offset_m: [-0.016, 0.0, 0.011], to_m: [0.021, -0.0064, 0.011], blend_m: 0.008}
    - {bone: clavicle_l, shape: capsule, radius_m: 0.052, offset_m: [0.02, 0, 0], to_m: [0.15, 0, 0], blend_m: 0.012}   # shoulder
    - {bone: upper_arm_l, shape: cone, radius_m: 0.048, end_radius_m: 0.038, to_m: [0.28, 0, 0], blend_m: 0.012}
    - {bone: forearm_l, shape: cone, radius_m: 0.040, end_radius_m: 0.029, to_m: [0.25, 0, 0], blend_m: 0.012}
    - {bone: hand_l, shape: ellipsoid, radii_m: [0.062, 0.050, 0.025], offset_m: [0.055, 0, 0], blend_m: 0.012}      # palm
    - {bone: hand_l, shape: capsule, radius_m: 0.014, offset_m: [0.03, 0.035, 0], to_m: [0.085, 0.068, 0], blend_m: 0.006}  # thumb
    - {bone: fingers_l, shape: capsule, radius_m: 0.0115, offset_m: [-0.005, -0.036, 0], to_m: [0.06, -0.036, 0], blend_m: 0.006}
    - {bone: fingers_l, shape: capsule, radius_m: 0.0115, offset_m: [-0.005, -0.012, 0], to_m: [0.074, -0.012, 0], blend_m: 0.006}
    - {bone: fingers_l, shape: capsule, radius_m: 0.0115, offset_m: [-0.005, 0.012, 0], to_m: [0.078, 0.012, 0], blend_m: 0.006}
    - {bone: fingers_l, shape: capsule, radius_m: 0.0115, offset_m: [-0.005, 0.036, 0], to_m: [0.068, 0.036, 0], blend_m: 0.006}
    - {bone: clavicle_r, shape: capsule, radius_m: 0.052, offset_m: [0.02, 0, 0], to_m: [0.15, 0, 0], blend_m: 0.012}   # shoulder
    - {bone: upper_arm_r, shape: cone, radius_m: 0.048, end_radius_m: 0.038, to_m: [0.28, 0, 0], blend_m: 0.012}
    - {bone: forearm_r, shape: cone, radius_m: 0.040, end_radius_m: 0.029, to_m: [0.25, 0, 0], blend_m: 0.012}
    - {bone: hand_r, shape: ellipsoid, radii_m: [0.062, 0.050, 0.025], offset_m: [0.055, 0, 0], blend_m: 0.012}      # palm
    - {bone: hand_r, shape: capsule, radius_m: 0.014, offset_m: [0.03, 0.035, 0], to_m: [0.085, 0.068, 0], blend_m: 0.006}  # thumb
    - {bone: fingers_r, shape: capsule, radius_m: 0.0115, offset_m: [-0.005, -0.036, 0], to_m: [0.06, -0.036, 0], blend_m: 0.006}
    - {bone: fingers_r, shape: capsule, radius_m: 0.0115, offset_m: [-0.005, -0.012, 0], to_m: [0.074, -0.012, 0], blend_m: 0.006}
    - {bone: fingers_r, shape: capsule, radius_m: 0.0115, offset_m: [-0.005, 0.012, 0], to_m: [0.078, 0.012, 0], blend_m: 0.006}
    - {bone: fingers_r, shape: capsule, radius_m: 0.0115, offset_m: [-0.005, 0.036, 0], to_m: [0.068, 0.036, 0], blend_m: 0.006}
