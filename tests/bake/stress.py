"""The limit-riding show of the bake tests and benchmark: steps the limiter turns into bang-bang moves at the
acceleration and speed limits of arm3 (the shoulder and wrist), and a fast ramp (the elbow)."""

STRESS = """name: stress
rig: {rig}
tracks:
  shoulder:
    interp: step
    keys: [[0, 0], [0.5, 80], [1.3, -80], [2.0, 60], [2.4, -70], [3.5, 0]]
  wrist:
    interp: step
    keys: [[0, 0], [0.4, 140], [1.0, -140], [1.5, 100], [1.8, -120], [2.9, 140], [3.5, 0]]
  elbow:
    keys: [[0, 0], [1, 120], [2, 0], [3.5, 0]]
"""
