# hero_two_bus: the hero puppet of hero.yaml with its arms on a second bus, for shows that outgrow one.
# The same bones, joints and servos; the torso, neck and face stay on the `body` bus (/dev/ttyUSB0) and both
# arms go on the `arms` bus (/dev/ttyUSB1). Each servo names its bus; IDs are unique per bus, so the arms
# count from 1 again. `puppetrig scan --port /dev/ttyUSB0 --port /dev/ttyUSB1` finds them all.
name: hero_two_bus
control_rate_hz: 100
on_stop: hold
on_fault: stop
buses:                   # one U2D2 a bus: each bus's sync write and read run at the same time as the other's
  body: {port: /dev/ttyUSB0, baudrate: 3000000}   # torso, neck and face: 10 servos
  arms: {port: /dev/ttyUSB1, baudrate: 3000000}   # both arms: 14 servos, IDs from 1 again (unique per bus)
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
            servo: {bus: body, id: 1, model: XM540-W270, zero_ticks: 2048}}
  # --- neck and head ---------------------------------------------------------------
  - name: neck             # zero length: pan and tilt axes cross
    parent: torso
    length: 0.0
    joint: {name: neck_pan, axis: tangent, range_deg: [-80, 80], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {bus: body, id: 2, model: XM430-W210, zero_ticks: 2048}}
  - name: neck_upper
    parent: neck
    length: 0.08
    joint: {name: neck_tilt, axis: binormal, range_deg: [-30, 40], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {bus: body, id: 3, model: XM430-W350, zero_ticks: 2048}}
  - name: head
    parent: neck_upper
    length: 0.20
    mass_kg: 0.9
    joint: {name: head_roll, axis: normal, range_deg: [-25, 25], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {bus: body, id: 4, model: XM430-W210, zero_ticks: 2048}}
  - name: jaw
    parent: head
    attach: [0.03, 0.05, 0]
    rest_deg: {binormal: 90}   # points forward; its normal points down
    length: 0.09
    joint: {name: jaw, axis: binormal, range_deg: [0, 35], max_speed_dps: 360, max_accel_dps2: 4000,
            servo: {bus: body, id: 5, model: XL330-M288, zero_ticks: 2048}}
  - name: eyes
    parent: head
    attach: [0.11, 0.08, 0]
    rest_deg: {binormal: 90}
    length: 0.0
    joint: {name: eyes_pan, axis: [0, -1, 0], range_deg: [-35, 35], max_speed_dps: 600, max_accel_dps2: 12000,
            servo: {bus: body, id: 6, model: XL330-M077, zero_ticks: 2048}}
  - name: gaze
    parent: eyes
    length: 0.025
    joint: {name: eyes_tilt, axis: [0, 0, -1], range_deg: [-25, 25], max_speed_dps: 600, max_accel_dps2: 12000,
            servo: {bus: body, id: 7, model: XL330-M077, zero_ticks: 2048}}
  - name: lids             # the lids pivot on the eyeballs' centre, like a real eye mechanism
    parent: head
    attach: [0.11, 0.08, 0]
    rest_deg: {binormal: 90}
    length: 0.03
    # positive closes (blink); 5 deg of room past open for the light lid's overshoot when it snaps open
    joint: {name: lids, axis: binormal, range_deg: [-5, 70], max_speed_dps: 900, max_accel_dps2: 20000,
            servo: {bus: body, id: 8, model: XL330-M077, zero_ticks: 2048}}
  - name: brow_l
    parent: head
    attach: [0.15, 0.08, 0.03]
    rest_deg: {normal: -90}
    length: 0.03
    joint: {name: brow_l, axis: normal, range_deg: [-30, 30], max_speed_dps: 300, max_accel_dps2: 3000,
            servo: {bus: body, id: 9, model: XL330-M077, zero_ticks: 2048}}
  - name: brow_r
    parent: head
    attach: [0.15, 0.08, -0.03]
    rest_deg: {normal: 90}
    length: 0.03
    joint: {name: brow_r, axis: [0, -1, 0], range_deg: [-30, 30], max_speed_dps: 300, max_accel_dps2: 3000,
            servo: {bus: body, id: 10, model: XL330-M077, zero_ticks: 2048}}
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
            servo: {bus: arms, id: 1, model: XM430-W350, zero_ticks: 2048}}
  - name: shoulder_roll_l
    parent: shoulder_l
    length: 0.0
    joint: {name: shoulder_roll_l, axis: normal, range_deg: [-10, 150], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {bus: arms, id: 2, model: XM430-W350, zero_ticks: 2048}}
  - name: upper_arm_l
    parent: shoulder_roll_l
    length: 0.28
    mass_kg: 0.35
    joint: {name: arm_twist_l, axis: tangent, range_deg: [-90, 90], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {bus: arms, id: 3, model: XM430-W210, zero_ticks: 2048}}
  - name: forearm_l
    parent: upper_arm_l
    length: 0.25
    mass_kg: 0.25
    joint: {name: elbow_l, axis: binormal, range_deg: [0, 140], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {bus: arms, id: 4, model: XM430-W210, zero_ticks: 2048}}
  - name: wrist_l          # zero length: twist, then flex
    parent: forearm_l
    length: 0.0
    joint: {name: wrist_twist_l, axis: tangent, range_deg: [-120, 120], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {bus: arms, id: 5, model: XL430-W250, zero_ticks: 2048}}
  - name: hand_l
    parent: wrist_l
    length: 0.10
    joint: {name: wrist_flex_l, axis: binormal, range_deg: [-60, 60], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {bus: arms, id: 6, model: XL430-W250, zero_ticks: 2048}}
  - name: fingers_l
    parent: hand_l
    length: 0.08
    joint: {name: grip_l, axis: binormal, range_deg: [0, 90], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {bus: arms, id: 7, model: XL430-W250, zero_ticks: 2048}}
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
            servo: {bus: arms, id: 8, model: XM430-W350, zero_ticks: 2048}}
  - name: shoulder_roll_r
    parent: shoulder_r
    length: 0.0
    joint: {name: shoulder_roll_r, axis: [0, -1, 0], range_deg: [-10, 150], max_speed_dps: 120, max_accel_dps2: 500,
            servo: {bus: arms, id: 9, model: XM430-W350, zero_ticks: 2048}}
  - name: upper_arm_r
    parent: shoulder_roll_r
    length: 0.28
    mass_kg: 0.35
    joint: {name: arm_twist_r, axis: [-1, 0, 0], range_deg: [-90, 90], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {bus: arms, id: 10, model: XM430-W210, zero_ticks: 2048}}
  - name: forearm_r
    parent: upper_arm_r
    length: 0.25
    mass_kg: 0.25
    joint: {name: elbow_r, axis: binormal, range_deg: [0, 140], max_speed_dps: 150, max_accel_dps2: 600,
            servo: {bus: arms, id: 11, model: XM430-W210, zero_ticks: 2048}}
  - name: wrist_r
    parent: forearm_r
    length: 0.0
    joint: {name: wrist_twist_r, axis: [-1, 0, 0], range_deg: [-120, 120], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {bus: arms, id: 12, model: XL430-W250, zero_ticks: 2048}}
  - name: hand_r
    parent: wrist_r
    length: 0.10
    joint: {name: wrist_flex_r, axis: binormal, range_deg: [-60, 60], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {bus: arms, id: 13, model: XL430-W250, zero_ticks: 2048}}
  - name: fingers_r
    parent: hand_r
    length: 0.08
    joint: {name: grip_r, axis: binormal, range_deg: [0, 90], max_speed_dps: 240, max_accel_dps2: 1200,
            servo: {bus: arms, id: 14, model: XL430-W250, zero_ticks: 2048}}
shell:                   # a plain tube round the bones: this rig is about its buses (hero.yaml has the sculpt)
  generate: tube
  radius_m: 0.05
  weights: blend
