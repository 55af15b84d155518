"""The desk timeline's show editor: key edits in place in the file's text, saved only when they load back equal.

The expected texts are written out by hand here (the original with one number changed); the loaded shows are
checked at hand-worked times and angles.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.live.timeline_model import UNDO_STEPS, Timeline, compare_shows, load_text
from controller.show import load_show
from kinematics import ConfigError, load_rig

from ..kinematics.rigs import CONFIGS

ARM3 = CONFIGS / "rigs" / "arm3.yaml"

SHOW = """\
# wave_edit: a hand-written show with comments, anchors, holds and a cue
name: wave_edit
rig: {rig}
poses:
  up: &up {{shoulder: 60, elbow: 30}}   # an anchor, used below
  again: *up
moves:
  wiggle:
    wrist: &wave [[0, 0], [0.5, 20], [1.0, -20]]
cues:
  - {{t: 5.0, move: wiggle}}           # the wrist wiggles at 5 s
tracks:
  shoulder:
    interp: cubic        # the default, written out
    keys:
      - [0.0, 0]         # start at rest
      - [1.0, 45, linear]
      - {{t: 2.0, deg: 10.50, ease: in_out}}
      - [3.0, 20]
  elbow:
    keys: [[0, 0], [1.5, 30], {{dt: 0.5, ddeg: -10}}, [3.5, hold]]
  wrist:
    keys: *wave          # the same keys as the move, at the start
keyframes:
  - {{t: 4.0, pose: up}}
"""


@pytest.fixture
def rig():
    return load_rig(ARM3)


def write_show(folder: Path, text: str = SHOW) -> Path:
    path = folder / "wave_edit.yaml"
    path.write_text(text.format(rig=ARM3.as_posix()), encoding="utf-8")
    return path


def deg_at(path: Path, rig, joint: str, t: float) -> float:
    return math.degrees(load_show(path, rig=rig).sample([t])[0, rig.joint_index(joint)])


def test_an_edited_key_changes_only_its_number_and_the_backup_is_the_old_file(tmp_path, rig):
    path = write_show(tmp_path)
    old = path.read_text()
    tl = Timeline.open(path, rig, load_show)
    j = rig.joint_index("shoulder")
    assert [(k.t, k.deg) for k in tl.visible(j)] == [(0.0, 0.0), (1.0, 45.0), (2.0, 10.5), (3.0, 20.0),
                                                  (4.0, 60.0)]  # the last from the pose keyframe
    tl.set_key(j, 2, deg=12.25)
    assert tl.doc.text == old.replace("deg: 10.50,", "deg: 12.25,")
    tl.save(load_show)
    assert path.read_text() == old.replace("deg: 10.50,", "deg: 12.25,")
    assert (tmp_path / "wave_edit.yaml.bak").read_text() == old
    assert deg_at(path, rig, "shoulder", 2.0) == pytest.approx(12.25, abs=1e-9)
    assert deg_at(path, rig, "shoulder", 3.0) == pytest.approx(20.0, abs=1e-9)


def test_a_relative_key_after_an_edit_stays_where_it_was(tmp_path, rig):
    path = write_show(tmp_path)
    old = path.read_text()
    tl = Timeline.open(path, rig, load_show)
    tl.set_key(rig.joint_index("elbow"), 1, deg=40)  # 30 -> 40; the next key is "10 below", at 20
    line = "    keys: [[0, 0], [1.5, 40], {dt: 0.5, ddeg: -20}, [3.5, hold]]"
    assert tl.doc.text == old.replace("    keys: [[0, 0], [1.5, 30], {dt: 0.5, ddeg: -10}, [3.5, hold]]", line)
    tl.save(load_show)
    assert deg_at(path, rig, "elbow", 1.5) == pytest.approx(40.0, abs=1e-9)
    assert deg_at(path, rig, "elbow", 2.0) == pytest.approx(20.0, abs=1e-9)
    assert deg_at(path, rig, "elbow", 3.5) == pytest.approx(20.0, abs=1e-9)  # the hold of the 2 s key


def test_insert_delete_and_interp_keep_every_comment_and_anchor(tmp_path, rig):
    path = write_show(tmp_path)
    old = path.read_text()
    tl = Timeline.open(path, rig, load_show)
    s = rig.joint_index("shoulder")
    tl.insert_key([s], 2.5, [15.0])
    assert tl.doc.text == old.replace("      - [3.0, 20]\n", "      - [2.5, 15]\n      - [3.0, 20]\n")
    tl.delete_key(s, 1)  # [1.0, 45, linear]
    tl.set_key(s, 0, choice="ease out")  # a list key gains an ease: written alone as a mapping
    text = tl.doc.text
    assert "      - {t: 0.0, deg: 0, ease: out}         # start at rest\n" in text
    assert "[1.0, 45, linear]" not in text
    comments = [line.split("#", 1)[1] for line in old.splitlines() if "#" in line]
    assert all(c in text for c in comments)
    assert "&up" in text and "*up" in text and "&wave" in text and "*wave" in text
    tl.save(load_show)
    assert deg_at(path, rig, "shoulder", 2.5) == pytest.approx(15.0, abs=1e-9)


def test_keys_from_a_cue_a_keyframe_or_an_alias_are_refused_and_nothing_changes(tmp_path, rig):
    path = write_show(tmp_path)
    tl = Timeline.open(path, rig, load_show)
    text = tl.doc.text
    w, e = rig.joint_index("wrist"), rig.joint_index("elbow")
    cue_key = next(i for i, k in enumerate(tl.visible(w)) if k.t == 5.5)
    with pytest.raises(ValueError, match=r"cues\[0\] \(wiggle"):
        tl.set_key(w, cue_key, deg=10)
    with pytest.raises(ValueError, match="anchor"):
        tl.set_key(w, 1, deg=10)  # tracks.wrist.keys is *wave: the move's keys too
    kf = next(i for i, k in enumerate(tl.visible(e)) if k.t == 4.0)
    with pytest.raises(ValueError, match=r"keyframes\[0\].*edit the pose"):
        tl.nudge(e, kf, ddeg=1)
    with pytest.raises(ValueError, match="inside cues"):
        tl.insert_key([w], 5.2, [0.0])
    with pytest.raises(ValueError, match="outside its range"):
        tl.set_key(rig.joint_index("shoulder"), 1, deg=95)
    with pytest.raises(ValueError, match="pass its neighbour"):
        tl.set_key(rig.joint_index("shoulder"), 1, t=2.5)
    assert tl.doc.text == text and tl.can_undo == 0


def test_a_text_that_would_not_load_back_equal_is_refused_and_the_file_untouched(tmp_path, rig):
    path = write_show(tmp_path)
    old = path.read_bytes()
    tl = Timeline.open(path, rig, load_show)
    tl.set_key(rig.joint_index("shoulder"), 3, deg=21)
    tl.doc.text = tl.doc.text.replace("[3.0, 21]", "[3.0, 25]")  # as an editor bug would write it
    with pytest.raises(ConfigError) as err:
        tl.save(load_show)
    assert len(err.value.problems) == 1 and "would not load back" in err.value.problems[0]
    assert "shoulder" in err.value.problems[0]
    tl.doc.text = tl.doc.text.replace("[3.0, 25]", "[3.0, 200]")  # and one that does not load at all
    with pytest.raises(ConfigError, match="nothing saved"):
        tl.save(load_show)
    assert path.read_bytes() == old
    assert not (tmp_path / "wave_edit.yaml.bak").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wave_edit.yaml"]  # no trial file left behind


def test_save_then_undo_then_save_restores_the_file_exactly(tmp_path, rig):
    path = write_show(tmp_path)
    old = path.read_bytes()
    tl = Timeline.open(path, rig, load_show)
    tl.nudge(rig.joint_index("elbow"), 1, dt=0.01)
    tl.insert_key([rig.joint_index("shoulder")], 3.5, [5.0])
    tl.save(load_show)
    edited = path.read_bytes()
    assert edited != old
    tl.undo()
    tl.undo()
    assert not tl.can_undo and tl.can_redo == 2
    tl.save(load_show)
    assert path.read_bytes() == old
    assert (tmp_path / "wave_edit.yaml.bak").read_bytes() == edited
    tl.redo()
    tl.redo()
    assert tl.doc.text.encode() == edited


def test_undo_keeps_at_least_fifty_steps(tmp_path, rig):
    path = write_show(tmp_path)
    tl = Timeline.open(path, rig, load_show)
    s = rig.joint_index("shoulder")
    for k in range(60):
        tl.nudge(s, 3, ddeg=1 if k % 2 else -1)
    assert UNDO_STEPS >= 50 and tl.can_undo == 60
    for _ in range(60):
        tl.undo()
    assert tl.doc.text == path.read_text()


# --- random edit sequences -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def shared_show(tmp_path_factory):
    """One show file for every example (hypothesis runs a test many times within one function-scoped fixture)."""
    return write_show(tmp_path_factory.mktemp("show-edit")), load_rig(ARM3)

edits = st.lists(st.tuples(st.sampled_from(["deg", "t", "nudge", "insert", "delete", "interp"]),
                           st.sampled_from(["shoulder", "elbow"]), st.integers(0, 6),
                           st.floats(-1.0, 1.0)), min_size=1, max_size=8)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sequence=edits)
def test_random_edits_load_back_as_shown_and_undo_to_the_original(shared_show, sequence):
    show_path, arm3 = shared_show
    tl = Timeline.open(show_path, arm3, load_show)
    original = tl.doc.text
    done = 0
    for kind, joint, index, x in sequence:
        j = arm3.joint_index(joint)
        n = len(tl.visible(j))
        try:
            if kind == "deg":
                tl.set_key(j, index % n, deg=tl.visible(j)[index % n].deg + 20 * x)
            elif kind == "t":
                tl.set_key(j, index % n, t=tl.visible(j)[index % n].t + 0.3 * x)
            elif kind == "nudge":
                tl.nudge(j, index % n, dt=0.01 * np.sign(x), ddeg=np.sign(x))
            elif kind == "insert":
                tl.insert_key([j], 0.25 + 0.5 * index + 0.1 * x, [30 * x])
            elif kind == "delete":
                tl.delete_key(j, index % n)
            else:
                tl.set_key(j, index % n, choice=["linear", "ease in_out", "track default", "step"][index % 4])
        except ValueError:
            continue  # refused: it must have changed nothing (checked by the undo count)
        done += 1
        assert tl.can_undo == done
        assert compare_shows(tl.show(), load_text(tl.doc.text, show_path, arm3, load_show)) == ""
    for _ in range(done):
        tl.undo()
    assert tl.doc.text == original
    assert compare_shows(tl.show(), load_show(show_path, rig=arm3)) == ""


# --- teach's save into the file it read -------------------------------------------------------------------
def test_teach_saves_a_capture_into_its_show_keeping_everything_else(tmp_path, rig):
    from controller.live.teach import TeachBook

    path = write_show(tmp_path)
    old = path.read_text()
    book = TeachBook.from_show(path)
    book.capture_key(2.5, np.radians([15.0, 0.0, 0.0]), joints=["shoulder"])
    book.capture_pose("reach", np.radians([20.0, 40.0, 0.0]), joints=["shoulder", "elbow"])
    saved = book.save(path)
    want = old.replace("      - [3.0, 20]\n", "      - [2.5, 15, linear]\n      - [3.0, 20]\n")
    want = want.replace("poses:\n", "poses:\n  reach: {shoulder: 20, elbow: 40}\n")
    assert path.read_text() == want  # moves, cues, anchors, comments and the other keys as written
    assert (tmp_path / "wave_edit.yaml.bak").read_text() == old
    assert math.degrees(saved.sample([2.5])[0, 0]) == pytest.approx(15.0, abs=1e-9)
    with pytest.raises(ValueError, match="holds or relative keys"):
        book.capture_key(1.0, np.radians([0.0, 10.0, 0.0]), joints=["elbow"])
