# arm3: a three-servo desk arm (shoulder, elbow, wrist twist) on Robotis XL430-W250s.
# Build: a base plate with the shoulder servo on top, 3D-printed links, an U2D2 on USB.
# Frames: every bone's tangent (local x) runs along the bone; normal (y) and binormal (z = x cross y)
# complete it. Angles are degrees here; 0 is the pose drawn below.
#
#   hand   |  wrist twist about the forearm's axis
#   forearm|  elbow bends forward (positive)
#   upper  |  shoulder tips forward (positive)
#   base  ===
name: arm3
control_rate_hz: 100
on_stop: hold              # keep torque on at the end so the arm does not drop
bus: {port: /dev/ttyUSB0, baudrate: 1000000}
bones:
  - name: base             # the root: stands upright on the table
    length: 0.05
    origin: [0, 0, 0]
    tangent: [0, 0, 1]     # up
    normal: [1, 0, 0]      # forward; binormal = up x forward = left
  - name: upper_arm
    parent: base
    length: 0.20
    joint:
      name: shoulder
      axis: binormal       # left: positive turns up (tangent) toward forward (normal)
      range_deg: [-90, 90]
      max_speed_dps: 180
      max_accel_dps2: 900
      servo: {id: 1, model: XL430-W250, direction: 1, zero_ticks: 2048, gear_ratio: 1.0}
  - name: forearm
    parent: upper_arm
    length: 0.18
    joint:
      name: elbow
      axis: binormal
      range_deg: [-10, 135]
      max_speed_dps: 180
      max_accel_dps2: 900
      servo: {id: 2, model: XL430-W250, direction: 1, zero_ticks: 2048, gear_ratio: 1.0}
  - name: hand
    parent: forearm
    length: 0.08
    joint:
      name: wrist
      axis: tangent        # twists about the forearm's own axis
      range_deg: [-150, 150]
      max_speed_dps: 240
      max_accel_dps2: 1200
      servo: {id: 3, model: XL430-W250, direction: 1, zero_ticks: 2048, gear_ratio: 1.0}
shell:
  generate: tube           # a foam sleeve around the bones until the real shell is scanned
  radius_m: {base: 0.04, upper_arm: 0.035, forearm: 0.03, hand: 0.026}   # at each joint, metres
  taper: 0.25              # each bone's sleeve narrows by a quarter from its joint to its tip
  weights: blend
