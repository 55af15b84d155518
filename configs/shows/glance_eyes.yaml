# glance_eyes: glance (glance.yaml), with LED eyes and a brow light on DMX beside the joints (controller/show_channels.py).
# Play it on Art-Net with `puppetrig play configs/shows/glance_eyes.yaml --backend mock --dmx artnet:HOST`.
# The head has no lids, so there is no blink: `brow_up` plays on brow_l, and mirrored on brow_r.
name: glance_eyes
rig: ../rigs/head.yaml
moves:
  look_left:                      # key times are relative to the cue
    eyes_pan:                     # the eyes dart first, then settle as the neck catches up
      - [0, 0, linear]              # a saccade: `check` flags its corner, as it does conversation's
      - [0.1, 25]
      - {dt: 0.4, deg: 8}
      - {dt: 1.0, hold: true, ease: in_out}
      - {dt: 0.5, deg: 0}
    neck_pan:
      - {t: 0, deg: 0, ease: in_out}
      - [0.6, 30]
      - {dt: 0.9, hold: true, ease: in_out}   # a hold eases the way back out of rest
      - {dt: 0.5, deg: 0}
  brow_up:
    brow_l: [{t: 0, deg: 0, ease: in_out}, [0.25, 18], {dt: 0.3, hold: true, ease: in_out}, {dt: 0.3, deg: 0}]
  nod:
    neck_tilt: [{t: 0, deg: 0, ease: in_out}, {t: 0.3, deg: 10, ease: in_out}, {dt: 0.3, ddeg: -10}]
cues:
  - {t: 0.5, move: look_left}
  - {t: 3.0, move: brow_up}
  - {t: 3.0, move: brow_up, mirror: true}         # brow_l's keys on brow_r
  - {t: 4.0, move: look_left, mirror: {neck_pan: -neck_pan, eyes_pan: -eyes_pan}}   # look right
  - {t: 6.5, move: nod}
  - {t: 7.3, move: nod, speed: 1.2, scale: 0.6}    # a smaller, quicker second nod
  - {t: 8.5, move: brow_up, scale: 0.5}           # one brow, half way: quizzical
  - {t: 8.5, move: brow_up, scale: 0.25, mirror: true}
tracks:
  jaw:
    keys: [[0, 0], [6.0, hold], [6.15, 14], [6.3, 3], [6.45, 16], [6.7, 0], {dt: 2.6, hold: true}]
  eye_led_l:                      # lit as the head wakes, brighter while it looks round, a flicker on the nods
    interp: linear
    keys: [[0, 0], [0.5, 160], [1.1, 255], {t: 2.5, value: 160, ease: in_out}, [4.6, 255], {t: 6.0, value: 160},
           [6.5, 160, step], [6.6, 60, step], [6.8, 160, step], [7.3, 160, step], [7.4, 60, step], [7.6, 160],
           {dt: 1.2, hold: true}, [9.3, 0]]
  eye_led_r:                      # the same eye light, the other LED
    interp: linear
    keys: [[0, 0], [0.5, 160], [1.1, 255], {t: 2.5, value: 160, ease: in_out}, [4.6, 255], {t: 6.0, value: 160},
           [6.5, 160, step], [6.6, 60, step], [6.8, 160, step], [7.3, 160, step], [7.4, 60, step], [7.6, 160],
           {dt: 1.2, hold: true}, [9.3, 0]]
  brow_light:                     # 0..1: up with the brows
    keys: [[0, 0], [3.0, 0], {t: 3.25, value: 1, ease: out}, [3.55, hold], {t: 3.85, value: 0.2}, [8.5, 0.2],
           [8.75, 0.6], [9.35, 0]]
channels:                         # DMX slots (universe, 1-based address); on_stop 0 (dark) unless given
  eye_led_l: {universe: 0, address: 1}
  eye_led_r: {universe: 0, address: 2}
  brow_light: {universe: 0, address: 3, range: unit}
