# twist: arm3 raises its forearm and twists the wrist 150 degrees each way: the show that tells DQS from LBS.
# Linear blend skinning (LBS) averages the forearm's and the hand's matrices at the wrist, so the sleeve
# pinches there like a candy wrapper (to cos(75 deg) = 26 % of its radius at 150 degrees); dual quaternions
# (DQS) turn it and keep its volume. `make demo` renders both at the largest twist:
#   puppetrig preview configs/shows/twist.yaml --at 2.8 --compare lbs --out out/twist-dqs-lbs.png
name: twist
rig: ../rigs/arm3.yaml
loop: false
tracks:
  shoulder:
    keys: [{t: 0.0, deg: 0, ease: in_out}, {t: 1.2, deg: 40, ease: in_out}, {t: 8.6, deg: 40, ease: in_out}, [9.8, 0]]
  elbow:
    keys: [{t: 0.0, deg: 0, ease: in_out}, {t: 1.2, deg: 50, ease: in_out}, {t: 8.6, deg: 50, ease: in_out}, [9.8, 0]]
  wrist:
    interp: min_jerk                 # each turn a smooth point-to-point move, within the servo's 240 deg/s
    keys:
      - [0.0, 0]
      - [1.2, 0]
      - [2.8, 150]                   # the range end: a full twist one way ...
      - [3.6, 150]
      - [6.2, -150]                  # ... and the other
      - [7.0, -150]
      - [8.6, 0]
