"""Shows whose jaw is made from their sound: ``tracks: {jaw: {from_audio: {...}}}`` (issue 13)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from kinematics import ConfigError

from controller.cli import main
from controller.cli.shows import load_show_for_cli
from controller.safety import check_commands, limits_of
from controller.show import load_show

from tests.controller.audio.synth_voice import syllables

ROOT = Path(__file__).resolve().parents[3]
HEAD = ROOT / "configs/rigs/head.yaml"
TALK = ROOT / "configs/shows/talk.yaml"
SR = 16000


def _show(tmp_path, tracks, audio=True, name="talk"):
    data = {"name": name, "rig": str(HEAD), "tracks": tracks}
    if audio:
        data["audio"] = {"file": "voice.wav", "offset_s": 1.0}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _voice(tmp_path, onsets, durations):
    import soundfile

    soundfile.write(tmp_path / "voice.wav", syllables(onsets, durations, 2.0, sr=SR), SR, subtype="FLOAT")


def _first_open_s(show, joint="jaw"):
    t = np.arange(0, show.duration + 0.01, show.rig.dt)
    deg = np.degrees(show.sample(t)[:, show.rig.joint_index(joint)])
    return float(t[np.argmax(deg > 0.05)])


def test_the_example_show_makes_its_jaw_and_keeps_its_keyed_tracks():
    show = load_show_for_cli(TALK)
    rig = show.rig
    jaw = rig.joint_index("jaw")
    assert show.tracks[jaw] is not None and show.tracks[jaw].n_keys > 20
    raw = yaml.safe_load(TALK.read_text())
    for name in raw["tracks"]:
        if name != "jaw":
            assert show.tracks[rig.joint_index(name)].n_keys == len(raw["tracks"][name]["keys"])
    t = np.arange(int(show.duration / rig.dt) + 2) * rig.dt
    angles = show.sample(t)
    assert check_commands(angles[1:], limits_of(rig), rig.dt, angles[0], names=rig.joint_names) == []
    # the line's first sound ("h" of "hello") is at 0.3 - 0.07 s of the file, which plays from 0.5 s
    assert 0.5 + 0.23 - 0.023 - 0.02 <= _first_open_s(show) <= 0.5 + 0.3


def test_check_of_the_example_show_is_clean(capsys):
    assert main(["check", str(TALK)]) == 0
    assert "it plays as written" in capsys.readouterr().out


def test_the_jaw_follows_the_sound_file_as_it_is_now(tmp_path):
    path = _show(tmp_path, {"jaw": {"from_audio": {"threshold_db": -35, "lead_ms": 0}}})
    _voice(tmp_path, [0.2], [0.3])
    first = _first_open_s(load_show_for_cli(path))
    _voice(tmp_path, [0.7], [0.3])  # a new take, half a second later: no edit to the show
    second = _first_open_s(load_show_for_cli(path))
    assert first == pytest.approx(1.2, abs=0.02) and second == pytest.approx(1.7, abs=0.02)


def test_a_loader_that_cannot_make_the_track_refuses_the_show(tmp_path):
    _voice(tmp_path, [0.2], [0.3])
    path = _show(tmp_path, {"jaw": {"from_audio": {}}})
    with pytest.raises(ConfigError) as err:
        load_show(path)
    assert err.value.problems == [f"{path.name}: tracks.jaw.from_audio: this command plays keyed tracks only; "
                                  f"write the keys with `puppetrig jaw AUDIO --into {path.name} --out SHOW.yaml`"]


@pytest.mark.parametrize("tracks, audio, line", [
    ({"jaw": {"from_audio": {}}}, False, "talk.yaml: tracks.jaw.from_audio: makes the track from the show's sound"),
    ({"jaw": {"from_audio": {}, "keys": [[0, 0]]}}, True, "talk.yaml: tracks.jaw: "),
    ({"jaw": {"from_audio": {"threshold_db": 5}}}, True, "talk.yaml: tracks.jaw.from_audio.threshold_db: "),
    ({"jaw": {"from_audio": {"opn": 0.5}}}, True, "talk.yaml: tracks.jaw.from_audio.opn: "),
    ({"jaw": {"from_audio": {"full_db": -50, "threshold_db": -40}}}, True,
     "talk.yaml: tracks.jaw.from_audio.full_db: -50 dB must be above threshold_db -40 dB"),
    ({"jaw": {"from_audio": {"band_hz": [9000, 12000]}}}, True,
     "talk.yaml: tracks.jaw.from_audio.band_hz: 9000 Hz is above what a 16000 Hz recording holds"),
])
def test_bad_from_audio_is_one_line_naming_the_field(tmp_path, tracks, audio, line, capsys):
    _voice(tmp_path, [0.2], [0.3])
    path = _show(tmp_path, tracks, audio=audio)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(line), err


def test_brows_can_follow_another_band_beside_the_jaw(tmp_path):
    _voice(tmp_path, [0.2], [0.3])
    path = _show(tmp_path, {"jaw": {"from_audio": {}},
                            "brow_l": {"from_audio": {"band_hz": [300, 2500], "open": 0.5, "lead_ms": 0}}})
    show = load_show_for_cli(path)
    assert _first_open_s(show, "brow_l") == pytest.approx(1.2, abs=0.02)
    brow = np.degrees(show.sample(np.arange(0, 2.0, 0.01))[:, show.rig.joint_index("brow_l")])
    assert brow.max() == pytest.approx(0.5 * 30, abs=0.5)


def test_keyframes_that_set_a_jaw_made_from_sound_are_refused(tmp_path):
    _voice(tmp_path, [0.2], [0.3])
    path = _show(tmp_path, {"jaw": {"from_audio": {}}})
    data = yaml.safe_load(path.read_text())
    data.update(poses={"gape": {"jaw": 20}}, keyframes=[{"t": 1.0, "pose": "gape"}])
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"tracks.jaw.from_audio: keyframes also set jaw"):
        load_show_for_cli(path)


def test_the_committed_voice_line_is_what_its_script_makes():
    import soundfile

    spec = importlib.util.spec_from_file_location("make_line", ROOT / "configs/audio/make_line.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    made = module.make_line()
    stored, rate = soundfile.read(ROOT / "configs/audio/line.wav", dtype="float32")
    assert rate == module.SR and stored.shape == made.shape
    assert np.abs(stored - made).max() <= 2 / 32768  # 16-bit rounding
    assert (ROOT / "configs/audio/line.wav").stat().st_size <= 150_000
    assert math.isclose(np.abs(made).max(), 0.7, rel_tol=1e-6)
