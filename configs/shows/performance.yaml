# performance: twenty seconds of the hero's face. It wakes up, looks left and right with the eyes leading the
# neck, lifts its brows in surprise, blinks twice, talks for five seconds and settles with a slow, sleepy blink.
# Written with moves placed by cues, holds, relative keys and mirrors (README: "Writing less"): 35 keys (5 moves
# and 4 tracks) and 27 cues, for what takes 109 keys written flat (tests/controller/test_performance.py counts
# them). Only the eyes' saccade is over a limit in `check`, on purpose.
name: performance
rig: ../rigs/hero.yaml
moves:
  look_left:                      # the eyes dart first, then settle as the neck catches up
    eyes_pan:
      - [0, 0, linear]              # a saccade: check flags its corner on purpose
      - [0.1, 25]
      - {dt: 0.4, deg: 8}
      - {dt: 1.0, hold: true, ease: in_out}
      - {dt: 0.5, deg: 0}
    neck_pan:
      - {t: 0, deg: 0, ease: in_out}
      - [0.6, 30]
      - {dt: 0.9, hold: true, ease: in_out}   # a hold eases the way back out of rest
      - {dt: 0.5, deg: 0}
  blink:                          # lids: positive closes
    lids: [[0, 0, min_jerk], [0.14, 60, min_jerk], {dt: 0.18, deg: 0}]
  brow_up:                        # on brow_l; `mirror: true` plays it on brow_r
    brow_l: [{t: 0, deg: 0, ease: in_out}, [0.2, 22], {dt: 0.8, hold: true, ease: in_out}, {dt: 0.4, deg: 0}]
  syllable:                       # one open-and-close of the jaw; cues give it length and size
    jaw: [[0, 2, min_jerk], [0.14, 12, min_jerk], {dt: 0.14, deg: 2}]   # lips apart, never slammed shut
  nod:
    neck_tilt: [{t: 0, deg: 0, ease: in_out}, {t: 0.3, deg: 10, ease: in_out}, {dt: 0.3, ddeg: -10}]
cues:
  - {t: 3.0, move: look_left}
  - {t: 4.2, move: blink}                          # a blink as the eyes turn
  - {t: 5.5, move: look_left, mirror: {neck_pan: -neck_pan, eyes_pan: -eyes_pan}}   # look right
  - {t: 8.2, move: brow_up}                        # surprise
  - {t: 8.2, move: brow_up, mirror: true}
  - {t: 9.6, move: blink, speed: 0.8}              # a slower blink after the surprise
  - {t: 10.0, move: syllable}                    # five seconds of talking, 16 syllables
  - {t: 10.35, move: syllable, scale: 0.7}
  - {t: 10.7, move: syllable, speed: 0.8, scale: 1.2}
  - {t: 11.1, move: syllable, scale: 0.7}
  - {t: 11.45, move: syllable}
  - {t: 11.8, move: syllable, speed: 1.2, scale: 0.8}
  - {t: 12.1, move: syllable, scale: 0.9}
  - {t: 12.45, move: syllable, speed: 0.7, scale: 1.3}   # a stressed syllable
  - {t: 13.1, move: syllable, scale: 0.7}
  - {t: 13.45, move: syllable}
  - {t: 13.8, move: syllable, scale: 0.7}
  - {t: 14.15, move: syllable, speed: 0.9, scale: 1.1}
  - {t: 14.55, move: syllable, scale: 0.7}
  - {t: 14.9, move: syllable, scale: 0.8}
  - {t: 15.25, move: syllable, speed: 0.8, scale: 0.9}
  - {t: 15.65, move: syllable, scale: 0.7}
  - {t: 11.5, move: nod, scale: 0.5}               # nods on the stressed words
  - {t: 13.8, move: nod, speed: 1.3, scale: 0.4}
  - {t: 16.5, move: brow_up, scale: 0.3}           # one brow, a little: the last word was a joke
  - {t: 17.0, move: nod, speed: 0.6}               # settles
  - {t: 18.0, move: blink, speed: 0.5}             # a slow, sleepy blink
tracks:
  lids:                           # wakes with the lids half shut, ends a little heavy
    keys: [{t: 0, deg: 55, ease: in_out}, [1.6, 0], {t: 18.7, hold: true, ease: in_out}, [19.5, 20], {t: 20.0, hold: true}]
  neck_tilt:                      # the head rises as it wakes
    keys: [{t: 0, deg: 25, ease: in_out}, [2.2, 0]]
  jaw:                            # parts the lips before the first word, closes after the last
    keys: [{t: 9.6, deg: 0, ease: in_out}, {t: 16.2, deg: 0}]
  head_roll:
    keys: [{t: 16.4, deg: 0, ease: in_out}, [16.9, 8], {dt: 1.6, hold: true, ease: in_out}, {dt: 0.8, deg: 0}]
