"""`puppetrig jaw` as a user runs it: a show `check` passes, --into keeps the rest, bad input is one line."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from controller.cli import main
from controller.show import load_show

from tests.controller.audio.synth_voice import syllables

ROOT = Path(__file__).resolve().parents[3]
HEAD = ROOT / "configs/rigs/head.yaml"
SR = 22050


@pytest.fixture
def voice(tmp_path):
    import soundfile

    path = tmp_path / "line.wav"
    y = syllables([0.3, 0.8, 1.4], [0.3, 0.4, 0.2], 2.0, sr=SR)
    soundfile.write(path, np.stack([y, 0.5 * y], axis=1), SR, subtype="PCM_16")  # stereo: it is mixed to mono
    return path


def test_jaw_writes_a_show_that_check_passes(voice, tmp_path, capsys):
    out = tmp_path / "jaw.show.yaml"
    plot = tmp_path / "jaw.png"
    assert main(["jaw", str(voice), "--rig", str(HEAD), "--out", str(out), "--plot", str(plot)]) == 0
    said = capsys.readouterr().out
    assert f"wrote {out}: jaw track of " in said and "lead 23 ms (the XL330-M288's lag)" in said
    assert plot.stat().st_size > 10_000
    show = load_show(out)
    assert show.audio is not None and show.audio.path.resolve() == voice.resolve() and show.audio.offset_s == 0.0
    assert [j for j, tr in zip(show.rig.joint_names, show.tracks) if tr is not None] == ["jaw"]
    assert main(["check", str(out)]) == 0
    assert "it plays as written" in capsys.readouterr().out


def test_into_replaces_the_jaw_and_keeps_every_other_track(voice, tmp_path, capsys):
    src = (ROOT / "configs/shows/conversation.yaml").read_text().replace("../rigs/head.yaml", str(HEAD))
    into = tmp_path / "conversation.yaml"
    into.write_text(src)
    out = tmp_path / "talk.yaml"
    assert main(["jaw", str(voice), "--into", str(into), "--out", str(out), "--offset-s", "2.5",
                 "--lead-ms", "30"]) == 0
    before, after = load_show(into), load_show(out)
    jaw = before.rig.joint_index("jaw")
    t = np.arange(0, 6.0, 0.01)
    a, b = before.sample(t), after.sample(t)
    others = [j for j in range(before.rig.n_joints) if j != jaw]
    np.testing.assert_array_equal(a[:, others], b[:, others])
    assert after.name == before.name and after.poses.keys() == before.poses.keys()
    assert after.audio.offset_s == 2.5
    keys = after.tracks[jaw]
    first_open = float(keys.times[np.argmax(np.degrees(keys.values) > 0.01)])
    assert 2.5 + 0.3 - 0.03 - 0.02 <= first_open <= 2.5 + 0.3 - 0.03 + 0.01
    capsys.readouterr()
    assert main(["check", str(out)]) == 0
    assert "jaw: asks" not in capsys.readouterr().out  # the jaw is within its limits (eyes_pan's steps are not)
    # into itself, in place: the same tracks again
    assert main(["jaw", str(voice), "--into", str(out), "--out", str(out), "--lead-ms", "30"]) == 0
    np.testing.assert_array_equal(load_show(out).sample(t)[:, others], a[:, others])


def test_help_prints_the_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["jaw", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for piece in ("(default -40)", "(default 20)", "default 120)", "(default 0.8)", "(default 0.5)",
                  "servo's lag", "--plot", "(default 250 3000:"):
        assert piece in text


@pytest.mark.parametrize("argv, line", [
    (["{tmp}/none.wav", "--rig", "{head}", "--out", "{tmp}/o.yaml"], "AUDIO: {tmp}/none.wav: no such file"),
    (["{tmp}", "--rig", "{head}", "--out", "{tmp}/o.yaml"], "AUDIO: {tmp}: is a folder, not a sound file"),
    (["{tmp}/text.wav", "--rig", "{head}", "--out", "{tmp}/o.yaml"], "AUDIO: {tmp}/text.wav: not a sound file"),
    (["{voice}", "--rig", "{head}", "--out", "{tmp}/o.txt"], "--out: {tmp}/o.txt: unknown suffix '.txt'"),
    (["{voice}", "--rig", "{head}", "--out", "{tmp}/o.yaml", "--joint", "tongue"], "--joint: 'tongue': no such joint"),
    (["{voice}", "--rig", "{head}", "--out", "{tmp}/o.yaml", "--open", "2"], "--open: 2.0 is not allowed"),
    (["{voice}", "--out", "{tmp}/o.yaml"], "--rig: missing"),
    (["{voice}", "--rig", "{tmp}/none.yaml", "--out", "{tmp}/o.yaml"], "--rig: {tmp}/none.yaml: no such file"),
    (["{voice}", "--into", "{tmp}", "--out", "{tmp}/o.yaml"], "--into: {tmp}: is a folder, not a YAML file"),
    (["{voice}", "--rig", "{head}", "--out", "{tmp}/o.yaml", "--band", "12000", "20000"],
     "--band: 12000 Hz is above what a 22050 Hz recording holds"),
    (["{voice}", "--rig", "{head}", "--out", "{tmp}/o.yaml", "--plot", "{tmp}/p.wav"], "--plot: {tmp}/p.wav: "),
])
def test_bad_input_is_one_line_exit_2_and_nothing_written(argv, line, voice, tmp_path, capsys):
    (tmp_path / "text.wav").write_text("not a sound\n")
    fill = {"tmp": str(tmp_path), "head": str(HEAD), "voice": str(voice)}
    assert main(["jaw", *[a.format(**fill) for a in argv]]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(line.format(**fill)), err
    assert not (tmp_path / "o.yaml").exists() and not (tmp_path / "o.txt").exists()


def test_into_a_show_whose_keyframes_set_the_jaw_is_refused(voice, tmp_path, capsys):
    show = tmp_path / "kf.yaml"
    show.write_text(f"name: kf\nrig: {HEAD}\nposes:\n  open: {{jaw: 10}}\nkeyframes:\n  - {{t: 1.0, pose: open}}\n")
    assert main(["jaw", str(voice), "--into", str(show), "--out", str(tmp_path / "o.yaml")]) == 2
    assert capsys.readouterr().err.startswith("kf.yaml: keyframes[0]: pose 'open' sets jaw")
    assert math.isfinite(load_show(show).duration)
