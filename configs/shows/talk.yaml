# talk: the head says its line (../audio/line.wav, made by ../audio/make_line.py) and its jaw follows the
# voice. The jaw has no keys: `from_audio` makes them from the sound every time the show is loaded, so a new
# recording re-times the jaw with no editing. To freeze the keys into the file instead:
#   puppetrig jaw configs/audio/line.wav --into configs/shows/talk.yaml --out talk_keys.yaml
name: talk
rig: ../rigs/head.yaml
loop: false
audio: {file: ../audio/line.wav, offset_s: 0.5, gain_db: 0}
tracks:
  jaw:
    from_audio: {threshold_db: -35, release_ms: 120, open: 0.8}
  neck_pan:
    keys: [[0.0, 0], {t: 0.6, deg: 0, ease: in_out}, {t: 1.4, deg: 15, ease: in_out}, {t: 2.6, deg: -10, ease: in_out},
           [3.6, 0]]
  neck_tilt:
    keys: [[0.0, 0], {t: 0.7, deg: 0, ease: in_out}, {t: 1.1, deg: -6, ease: in_out}, {t: 3.0, deg: 4, ease: in_out},
           [3.6, 0]]
  brow_l:
    keys: [[0.0, 0], [2.9, 0], {t: 3.05, deg: 20, ease: in_out}, [3.4, 0]]
  brow_r:
    keys: [[0.0, 0], [2.9, 0], {t: 3.05, deg: 20, ease: in_out}, [3.4, 0]]
