"""Holds, relative keys, moves placed by cues, mirrors, and the loader's warnings, against shows written flat by
hand (the expanded keys worked out from the rules in controller/show_moves.py's docstring)."""

import math

import numpy as np
import pytest
import yaml

from controller.show import load_show
from kinematics import ConfigError

from ..kinematics.rigs import CONFIGS

HEAD = str(CONFIGS / "rigs" / "head.yaml")


def write(tmp_path, body: dict, name="show.yaml", rig=HEAD):
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"name": "t", "rig": rig, **body}, sort_keys=False))
    return path


def problems(path) -> list[str]:
    with pytest.raises(ConfigError) as info:
        load_show(path)
    assert all(line.startswith(f"{path.name}: ") and "\n" not in line for line in info.value.problems)
    return info.value.problems


def same_motion(a, b, t_end):
    times = np.arange(0, t_end + 0.5, 0.005)
    np.testing.assert_allclose(a.sample(times), b.sample(times), rtol=0, atol=1e-9)


def deg(show, joint, t):
    return math.degrees(show.sample([t])[0, show.rig.joint_index(joint)])


def test_holds_and_relative_keys_equal_the_flat_show(tmp_path):
    written = write(tmp_path, {"tracks": {"neck_pan": {"interp": "linear", "keys": [
        [0, 0], [1, "hold"], {"dt": 0.5, "ddeg": 10}, {"t": 2, "hold": True, "ease": "in_out"},
        {"dt": 1, "deg": -20}, {"t": 3.5, "ddeg": 5}]}}}, "written.yaml")
    flat = write(tmp_path, {"tracks": {"neck_pan": {"interp": "linear", "keys": [
        [0, 0], [1, 0], [1.5, 10], {"t": 2, "deg": 10, "ease": "in_out"}, [3, -20], [3.5, -15]]}}}, "flat.yaml")
    a, b = load_show(written), load_show(flat)
    same_motion(a, b, 3.5)
    assert deg(a, "neck_pan", 1.25) == pytest.approx(5.0)  # linear, halfway from the hold at 0 to +10
    assert deg(a, "neck_pan", 2.5) == pytest.approx(-5.0)  # the ease's midpoint is the values' mean


@pytest.mark.parametrize("first, what", [([0, "hold"], "a hold"), ({"dt": 0.5, "deg": 3}, "a relative key (`dt`)"),
                                         ({"t": 0, "ddeg": 3}, "a relative key (`ddeg`)")])
def test_a_hold_or_relative_first_key_is_one_line(tmp_path, first, what):
    path = write(tmp_path, {"tracks": {"jaw": {"keys": [first, [1, 5]]}}})
    assert problems(path) == [f"show.yaml: tracks.jaw.keys[0]: {what} is taken from the previous key, and this "
                              "track has none before it; a track's first key gives `t` and `deg`"]


def test_a_key_needs_one_time_and_one_angle(tmp_path):
    path = write(tmp_path, {"tracks": {"jaw": {"keys": [[0, 0], {"t": 1, "dt": 1, "deg": 2},
                                                        {"t": 2, "deg": 2, "hold": True}]}}})
    assert problems(path) == [
        "show.yaml: tracks.jaw.keys[1]: give `t` (show seconds) or `dt` (seconds after the previous key), one of them",
        "show.yaml: tracks.jaw.keys[2]: give one of `deg`, `ddeg` (degrees from the previous key) or `hold: true` "
        "(the previous key's angle)"]


NOD = {"neck_tilt": [[0, 0, "linear"], [0.4, 20, "linear"], [0.8, 0]]}


def test_cue_speed_and_scale(tmp_path):
    show = load_show(write(tmp_path, {"moves": {"nod": NOD},
                                      "cues": [{"t": 1.0, "move": "nod", "speed": 2, "scale": 0.5}]}))
    track = show.tracks[show.rig.joint_index("neck_tilt")]
    np.testing.assert_allclose(track.times, [1.0, 1.2, 1.4])  # 1 + m / 2
    np.testing.assert_allclose(np.degrees(track.values), [0, 10, 0], atol=1e-12)  # 20 * 0.5
    assert deg(show, "neck_tilt", 1.1) == pytest.approx(5.0)
    assert show.duration == pytest.approx(1.4)


def test_mirror_true_swaps_l_and_r(tmp_path):
    show = load_show(write(tmp_path, {"moves": {"up": {"brow_l": [[0, 0, "linear"], [1, 20]], "jaw": [[0, 4]]}},
                                      "cues": [{"t": 0, "move": "up", "mirror": True}]}))
    assert show.tracks[show.rig.joint_index("brow_l")] is None
    assert deg(show, "brow_r", 0.5) == pytest.approx(10.0)
    assert deg(show, "jaw", 0.5) == pytest.approx(4.0)  # no `_l`/`_r`: stays where it is


def test_mirror_map_with_signs_works_both_ways(tmp_path):
    move = {"neck_pan": [[0, 0, "linear"], [1, 30]], "brow_l": [[0, 0, "linear"], [1, 10]],
            "brow_r": [[0, 0, "linear"], [1, 20]]}
    show = load_show(write(tmp_path, {"moves": {"look": move}, "cues": [
        {"t": 0, "move": "look", "mirror": {"neck_pan": "-neck_pan", "brow_l": "-brow_r"}}]}))
    assert deg(show, "neck_pan", 0.5) == pytest.approx(-15.0)  # paired with -itself: negated in place
    assert deg(show, "brow_r", 1.0) == pytest.approx(-10.0)  # brow_l's keys, negated
    assert deg(show, "brow_l", 1.0) == pytest.approx(-20.0)  # and brow_r's, the other way


def test_a_cue_wins_over_the_tracks_own_keys_and_says_so(tmp_path):
    cued = load_show(write(tmp_path, {"moves": {"nod": NOD}, "cues": [{"t": 1.0, "move": "nod"}],
                                      "tracks": {"neck_tilt": {"keys": [[0, 0], [1.3, 5], [3, 0]]}}}, "cued.yaml"))
    flat = load_show(write(tmp_path, {"tracks": {"neck_tilt": {"keys": [
        [0, 0], [1.0, 0, "linear"], [1.4, 20, "linear"], [1.8, 0], [3, 0]]}}}, "flat.yaml"))
    same_motion(cued, flat, 3)
    assert cued.warnings == ("cued.yaml: tracks.neck_tilt.keys[1]: at 1.3 s it lies inside cues[0] (nod on "
                             "neck_tilt, 1..1.8 s): the cue wins, this key is left out",)


def test_every_cue_problem_at_once(tmp_path):
    rig = (CONFIGS / "rigs" / "head.yaml").read_text().replace("brow_r", "brow_right")
    (tmp_path / "rig.yaml").write_text(rig)
    path = write(tmp_path, {
        "moves": {"nod": NOD, "wink": {"brow_l": [[0, 0], [0.2, 10]], "lidz": [[0, 0]]}},
        "cues": [{"t": 0, "move": "nodd"}, {"t": 1, "move": "wink", "mirror": True},
                 {"t": 2, "move": "nod"}, {"t": 2.5, "move": "nod"},
                 {"t": 5, "move": "wink", "mirror": {"brow_l": "-brow_rr"}}]}, rig=str(tmp_path / "rig.yaml"))
    assert problems(path) == [
        "show.yaml: moves.wink.lidz: no joint named 'lidz' in rig head (joints: neck_pan, neck_tilt, jaw, eyes_pan, "
        "eyes_tilt, brow_l, brow_right, lip)",
        "show.yaml: cues[0].move: no move named 'nodd'; did you mean 'nod'?",
        "show.yaml: cues[1].mirror: brow_l has no partner 'brow_r' in rig head (`mirror: true` swaps `_l` and `_r` "
        "joints; give the pairs instead, e.g. mirror: {brow_l: other_joint})",
        "show.yaml: cues[4].mirror.brow_l: no joint named 'brow_rr' in rig head; did you mean 'brow_l'?",
        "show.yaml: cues[3]: nod on neck_tilt at 2.5..3.3 s overlaps cues[2] (nod, 2..2.8 s); one cue at a time per "
        "joint"]


def test_a_bad_move_key_is_told_and_its_cues_left_out(tmp_path):
    path = write(tmp_path, {"moves": {"nod": {"neck_tilt": [[0, 0], [0.2, "x"]]}}, "cues": [{"t": 0, "move": "nod"}]})
    assert problems(path) == ["show.yaml: moves.nod.neck_tilt[1].deg: Input should be a valid number, unable to "
                              "parse string as a number"]


def test_a_cued_key_out_of_range_names_the_cue(tmp_path):
    path = write(tmp_path, {"moves": {"nod": NOD}, "cues": [{"t": 0, "move": "nod", "scale": 2}]})
    assert problems(path) == ["show.yaml: cues[0] (nod.neck_tilt, key 1): 40 deg is outside neck_tilt's range "
                              "-30..35 by 5 deg"]


def test_a_pose_between_a_tracks_keys_is_a_warning(tmp_path):
    show = load_show(write(tmp_path, {"poses": {"up": {"jaw": 10, "neck_pan": 5}},
                                      "tracks": {"jaw": {"keys": [[0, 0], [2, 0]]}},
                                      "keyframes": [{"t": 1, "pose": "up"}, {"t": 3, "pose": "up"}]}))
    assert show.warnings == ("show.yaml: keyframes[0]: pose 'up' at 1 s lands between jaw's keys at 0 s "
                             "(tracks.jaw.keys[0]) and 2 s (tracks.jaw.keys[1]); it is merged in as a key there "
                             "(move it, or take jaw out of the pose)",)
    assert deg(show, "jaw", 1) == pytest.approx(10.0)  # still merged, as before


GLANCE_FLAT = """
name: glance_flat
rig: ../rigs/head.yaml
tracks:
  neck_pan:
    keys: [{t: 0.5, deg: 0, ease: in_out}, [1.1, 30], {t: 2.0, deg: 30, ease: in_out}, [2.5, 0],
           {t: 4.0, deg: 0, ease: in_out}, [4.6, -30], {t: 5.5, deg: -30, ease: in_out}, [6.0, 0]]
  eyes_pan:
    keys: [[0.5, 0, linear], [0.6, 25], [1.0, 8], {t: 2.0, deg: 8, ease: in_out}, [2.5, 0],
           [4.0, 0, linear], [4.1, -25], [4.5, -8], {t: 5.5, deg: -8, ease: in_out}, [6.0, 0]]
  brow_l:
    keys: [{t: 3.0, deg: 0, ease: in_out}, [3.25, 18], {t: 3.55, deg: 18, ease: in_out}, [3.85, 0],
           {t: 8.5, deg: 0, ease: in_out}, [8.75, 9], {t: 9.05, deg: 9, ease: in_out}, [9.35, 0]]
  brow_r:
    keys: [{t: 3.0, deg: 0, ease: in_out}, [3.25, 18], {t: 3.55, deg: 18, ease: in_out}, [3.85, 0],
           {t: 8.5, deg: 0, ease: in_out}, [8.75, 4.5], {t: 9.05, deg: 4.5, ease: in_out}, [9.35, 0]]
  neck_tilt:
    keys: [{t: 6.5, deg: 0, ease: in_out}, {t: 6.8, deg: 10, ease: in_out}, [7.1, 0],
           {t: 7.3, deg: 0, ease: in_out}, {t: 7.55, deg: 6, ease: in_out}, [7.8, 0]]
  jaw:
    keys: [[0, 0], [6.0, 0], [6.15, 14], [6.3, 3], [6.45, 16], [6.7, 0], [9.3, 0]]
"""


def test_the_glance_example_equals_its_flat_form(tmp_path):
    (tmp_path / "glance_flat.yaml").write_text(GLANCE_FLAT.replace("../rigs/head.yaml", HEAD))
    glance, flat = load_show(CONFIGS / "shows" / "glance.yaml"), load_show(tmp_path / "glance_flat.yaml")
    same_motion(glance, flat, 9.35)
    assert glance.warnings == ()
    spec = yaml.safe_load((CONFIGS / "shows" / "glance.yaml").read_text())
    written = sum(len(k) for m in spec["moves"].values() for k in m.values()) + len(spec["tracks"]["jaw"]["keys"])
    assert (written, len(spec["cues"]), sum(t.n_keys for t in flat.tracks if t is not None)) == (23, 8, 47)


def test_a_cue_on_a_jaw_made_from_sound_is_refused(tmp_path):
    (tmp_path / "voice.wav").write_bytes(b"")  # only its presence is checked at load
    path = write(tmp_path, {"audio": {"file": "voice.wav"}, "tracks": {"jaw": {"from_audio": {}}},
                            "moves": {"gape": {"jaw": [[0, 0], [0.5, 20]]}}, "cues": [{"t": 1, "move": "gape"}]})
    assert problems(path) == ["show.yaml: tracks.jaw.from_audio: cues also set jaw; take it out of their moves "
                              "(its track is made from the sound)"]


def test_teach_refuses_to_save_what_it_would_flatten(tmp_path):
    """Teach writes tracks flat: a show with moves, cues or holds is refused in one line, nothing written."""
    from controller.live.teach import TeachBook

    book = TeachBook.from_show(CONFIGS / "shows" / "glance.yaml")
    out = tmp_path / "glance.yaml"
    with pytest.raises(ConfigError) as err:
        book.save(out)
    assert str(err.value).startswith("glance.yaml: moves, cues, tracks.jaw.keys[1]: teach cannot save")
    assert not out.exists()
