# glance: the head looks left and right with the eyes leading the neck, flashes its brows, nods, and says a
# few syllables. Written with reusable moves placed by cues, holds and relative keys (controller/show_moves.py);
# the same show written flat takes 47 keys; this one 23 keys and 8 cues.
# The head has no lids, so there is no blink: `brow_up` plays on brow_l, and mirrored on brow_r.
name: glance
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
