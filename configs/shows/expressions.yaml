# expressions: the head's surprise, for a show bible: it turns toward the audience's left, lifts its brows,
# drops its jaw and glances, holds, and settles; then sneers (the lip servo curls the upper lip, the brows
# drop) and settles again. `make demo` takes its still at the held surprise (t = 1.5 s).
name: expressions
rig: ../rigs/head.yaml
loop: false
poses:
  neutral: {neck_pan: 0, neck_tilt: 0, jaw: 0, brow_l: 0, brow_r: 0, eyes_pan: 0, eyes_tilt: 0, lip: 0}
  surprise: {neck_pan: -20, neck_tilt: -6, jaw: 24, brow_l: 25, brow_r: 25, eyes_pan: -12, eyes_tilt: 8, lip: 0}
  sneer: {neck_pan: 12, neck_tilt: 4, jaw: 4, brow_l: -8, brow_r: -8, eyes_pan: 6, eyes_tilt: -4, lip: 22}
keyframes:
  - {t: 0.0, pose: neutral, ease: in_out}
  - {t: 1.0, pose: surprise}
  - {t: 2.0, pose: surprise, ease: in_out}
  - {t: 3.0, pose: neutral, ease: in_out}
  - {t: 3.8, pose: sneer}
  - {t: 4.6, pose: sneer, ease: in_out}
  - {t: 5.4, pose: neutral}
