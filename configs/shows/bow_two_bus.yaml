# bow_two_bus: bow.yaml on the two-bus hero (hero_two_bus.yaml): the arms on one bus, torso, neck and face on
# the other, played side by side. `puppetrig play configs/shows/bow_two_bus.yaml --backend mock`
# Built from poses: each keyframe puts a key on every joint its pose names; joints a pose leaves
# out keep their own tracks (or rest at 0). A keyframe's ease shapes the move to the next one.
name: bow_two_bus
rig: ../rigs/hero_two_bus.yaml
loop: false
poses:
  stand: {neck_tilt: 0, head_roll: 0, shoulder_pitch_r: 0, shoulder_roll_r: 0, elbow_r: 0,
          wrist_flex_r: 0, torso_twist: 0, shoulder_pitch_l: 0, elbow_l: 0}
  present: {neck_tilt: -10, head_roll: 6, shoulder_pitch_r: 70, shoulder_roll_r: 35, elbow_r: 40,
            wrist_flex_r: -20, torso_twist: -10}
  sweep: {shoulder_pitch_r: 45, shoulder_roll_r: 5, elbow_r: 95, wrist_flex_r: 15, torso_twist: 5}
  bow: {neck_tilt: 35, head_roll: 0, shoulder_pitch_r: 40, shoulder_roll_r: 0, elbow_r: 110,
        shoulder_pitch_l: -20, elbow_l: 20, torso_twist: 0}
tracks:
  lids:                 # two blinks and a slow close during the bow
    keys: [[0, 0], [1.2, 0], [1.35, 65], [1.5, 0], [4.4, 0], {t: 4.6, deg: 50, ease: in_out}, [5.4, 50],
           {t: 5.6, deg: 50, ease: in_out}, [5.9, 0]]
  jaw:
    keys: [[0, 0], {t: 5.8, deg: 0, ease: in_out}, {t: 6.2, deg: 12, ease: in_out}, [6.8, 0]]
  grip_r:
    keys: [{t: 0, deg: 0, ease: in_out}, {t: 2.0, deg: 0, ease: in_out}, {t: 2.6, deg: 45, ease: in_out},
           {t: 4.0, deg: 45, ease: in_out}, [5.0, 10]]
keyframes:
  - {t: 0.0, pose: stand, ease: in_out}
  - {t: 1.8, pose: present}
  - {t: 2.6, pose: present, ease: in_out}
  - {t: 3.4, pose: sweep, ease: in_out}
  - {t: 5.0, pose: bow}
  - {t: 5.6, pose: bow, ease: in_out}
  - {t: 7.2, pose: stand}
