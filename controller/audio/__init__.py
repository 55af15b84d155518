"""Shows with a soundtrack: decoding (`decode`), the show's audio placed on its timeline (`soundtrack`), the
clock the control loop runs on while the sound plays (`clock`) and the playback device (`device`).

Nothing heavy is imported here: soundfile and miniaudio load inside the functions that need them.
"""
