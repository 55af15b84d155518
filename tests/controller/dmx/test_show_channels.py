"""The show's `channels:` block: loading, the key forms on channel tracks, and `check`'s one line per problem."""

from __future__ import annotations

import numpy as np
import pytest

from controller.cli import main
from controller.show import load_show

from .conftest import ROOT, write_show

SHOWS = ROOT / "configs" / "shows"


@pytest.mark.parametrize("name", ["wave", "glance", "bow", "conversation"])
def test_shows_without_channels_load_as_before(name):
    assert load_show(SHOWS / f"{name}.yaml").channels is None


def test_the_eye_led_show_moves_its_joints_as_glance_does():
    eyes, glance = load_show(SHOWS / "glance_eyes.yaml"), load_show(SHOWS / "glance.yaml")
    t = np.linspace(0, glance.duration, 500)
    np.testing.assert_array_equal(eyes.sample(t), glance.sample(t))
    assert [c.name for c in eyes.channels.channels] == ["eye_led_l", "eye_led_r", "brow_light"]
    assert eyes.duration == glance.duration


def test_channel_keys_take_the_joint_key_forms_with_values(tmp_path):
    show = load_show(write_show(tmp_path, """
        tracks:
          eye:
            interp: linear
            keys: [{t: 0, value: 20}, {dt: 1, dvalue: 100}, [2, hold], {t: 3, value: 220, ease: in_out}, [4, 20]]
          smoke: {keys: [[0, 0.5, step], [12, 1]]}
        channels:
          eye: {universe: 0, address: 12}
          smoke: {universe: 0, address: 20, range: unit, on_stop: 0.25}
          spare: {universe: 2, address: 1}
        """))
    eye = show.channels.sample([0, 0.5, 1, 1.5, 2, 2.5, 3, 3.5, 4])[:, 0]
    # linear 20 -> 120 over 1 s, held to 2 s, linear to 220 at 3 s, then eased (in_out: symmetric, so half way at
    # the middle, and slower than linear at the start) back to 20 at 4 s
    np.testing.assert_allclose(eye, [20, 70, 120, 120, 120, 170, 220, 120, 20], atol=1e-9)
    assert show.channels.sample([3.25])[0, 0] > 170
    assert show.channels.sample([11.9])[0, 1] == 0.5 and show.duration == 12  # a channel track sets the end
    assert show.channels.stop_values().tolist() == [0, 0.25, 0]
    assert any("channels.spare: no track" in w for w in show.warnings)


def _problems(tmp_path, body: str, capsys) -> list[str]:
    path = write_show(tmp_path, body)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()


@pytest.mark.parametrize("channel,track,line", [
    ("{universe: 0, address: 0}", "[[0, 0]]", "lights.yaml: channels.eye.address: Input should be greater than or "
                                              "equal to 1"),
    ("{universe: 0, address: 512, width: 2}", "[[0, 0]]", "lights.yaml: channels.eye.address: 512 with width 2 "
                                                          "runs to slot 513; a universe has slots 1..512"),
    ("{universe: 64000, address: 1}", "[[0, 0]]", "lights.yaml: channels.eye.universe: Input should be less than "
                                                  "or equal to 63999"),
    ("{universe: 0, address: 1, width: 3}", "[[0, 0]]", "lights.yaml: channels.eye.width: Input should be 1 or 2"),
    ("{universe: 0, address: 1, range: percent}", "[[0, 0]]", "lights.yaml: channels.eye.range: Input should be "
                                                             "'dmx' or 'unit'"),
    ("{universe: 0, adress: 1}", "[[0, 0]]", "lights.yaml: channels.eye.adress: unknown key; did you mean "
                                             "'address'?"),
    ("{universe: 0, address: 1}", "[[0, 0], [1, 300]]", "lights.yaml: tracks.eye.keys[1]: 300 is outside eye's "
                                                        "range 0..255 (an 8-bit DMX value; `range: unit` takes 0..1)"),
    ("{universe: 0, address: 1, range: unit}", "[[0, 1.5]]", "lights.yaml: tracks.eye.keys[0]: 1.5 is outside "
                                                            "eye's range 0..1 (`range: unit`)"),
    ("{universe: 0, address: 1, width: 2}", "[[0, 70000]]", "lights.yaml: tracks.eye.keys[0]: 70000 is outside "
                                                           "eye's range 0..65535 (a 16-bit DMX value"),
    ("{universe: 0, address: 1, on_stop: 256}", "[[0, 0]]", "lights.yaml: channels.eye.on_stop: 256 is outside the "
                                                           "channel's range 0..255"),
    ("{universe: 0, address: 1}", "[{t: 0, value: 0, out: [0.2, 10]}, [1, 9]]",
     "lights.yaml: tracks.eye.keys[0]: bezier handles (`in`/`out`) shape joint motion"),
    ("{universe: 0, address: 1}", "[{dt: 1, value: 3}]", "lights.yaml: tracks.eye.keys[0]: a relative key (`dt`) "
                                                         "is taken from the previous key"),
])
def test_check_tells_a_bad_channel_in_one_line(tmp_path, capsys, channel, track, line):
    lines = _problems(tmp_path, f"tracks:\n  eye: {{keys: {track}}}\nchannels:\n  eye: {channel}\n", capsys)
    assert len(lines) == 1 and lines[0].startswith(line), lines


def test_overlapping_channels_unknown_tracks_and_joint_names_are_told(tmp_path, capsys):
    lines = _problems(tmp_path, """
        tracks:
          fog: {keys: [[0, 0]]}
          eye: {keys: [[0, 0]]}
          eyee: {keys: [[0, 0]]}
          jaw: {keys: [[0, 0]]}
          glow: {from_audio: {}}
        channels:
          fog: {universe: 1, address: 12, width: 2}
          eye: {universe: 1, address: 13}
          other: {universe: 2, address: 13}
          jaw: {universe: 3, address: 1}
          glow: {universe: 3, address: 2}
        """, capsys)
    text = "\n".join(lines)
    assert ("lights.yaml: channels.eye.address: slot 13 of universe 1 is already fog's (address 12, width 2); "
            "one channel a slot") in lines
    assert "lights.yaml: tracks.eyee: no joint of rig head nor channel named 'eyee'; did you mean 'eye'?" in lines
    assert any(x.startswith("lights.yaml: channels.jaw: 'jaw' is also a joint of rig head") for x in lines)
    assert any(x.startswith("lights.yaml: tracks.glow.from_audio: makes joint tracks only") for x in lines)
    assert len(lines) == 4 and "other" not in text  # a channel without a track is a warning, not a problem


def test_a_refused_channel_leaves_its_track_untold(tmp_path, capsys):
    lines = _problems(tmp_path, "tracks:\n  eye: {keys: [[0, 0]]}\nchannels:\n  eye: {address: 1}\n", capsys)
    assert lines == ["lights.yaml: channels.eye.universe: missing (required)"]


def test_check_prints_the_channels_and_the_protocols_universe_0_rules_out(capsys):
    assert main(["check", str(SHOWS / "glance_eyes.yaml")]) == 0
    out = capsys.readouterr().out
    assert "DMX channels: 3 in universe(s) 0" in out and "eye_led_l" in out and "brow_light" in out
    assert "channels.eye_led_l.universe: 0 plays on Art-Net only" in out.replace("\n", " ")


@pytest.mark.parametrize("extra,line", [
    (["--dmx", "dmx:1"], "--dmx: 'dmx:1': give artnet[:HOST[:PORT]] or sacn[:HOST[:PORT]]"),
    (["--dmx", "sacn:7"], "--dmx: 'sacn:7': the universes come from the show's `channels:`"),
    (["--dmx", "artnet:127.0.0.1:70000"], "--dmx: 'artnet:127.0.0.1:70000': the port '70000' must be a number"),
    (["--dmx", "artnet:no-such-host.invalid"], "--dmx: 'artnet:no-such-host.invalid': cannot resolve host"),
    (["--dmx", "artnet", "--dmx-rate", "0"], "--dmx-rate: 0 must be a positive number"),
])
def test_play_refuses_a_bad_dmx_target_before_anything_moves(capsys, extra, line):
    assert main(["play", str(SHOWS / "glance_eyes.yaml"), "--backend", "mock", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(line), err


def test_play_refuses_sacn_for_a_show_on_universe_0_one_line_a_channel(capsys):
    assert main(["play", str(SHOWS / "glance_eyes.yaml"), "--backend", "mock", "--dmx", "sacn"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"glance_eyes.yaml: channels.{c}.universe: 0 is not a sACN universe (sACN takes 1..63999); "
                   "renumber the show's universes, or send it over Art-Net"
                   for c in ("eye_led_l", "eye_led_r", "brow_light")]


def test_play_refuses_dmx_for_a_show_without_channels(capsys):
    assert main(["play", str(SHOWS / "wave.yaml"), "--backend", "mock", "--dmx", "artnet"]) == 2
    assert capsys.readouterr().err.startswith("--dmx: wave.yaml has no `channels:`")
