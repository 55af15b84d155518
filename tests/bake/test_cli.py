"""`puppetrig bake` as a user runs it: what it writes and prints, and what it refuses (one line, exit 2, nothing
written)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from controller.bake import generate
from controller.cli import main

ROOT = Path(__file__).resolve().parents[2]
WAVE = ROOT / "configs" / "shows" / "wave.yaml"


def test_bake_posix_writes_the_player_and_prints_sizes_and_the_build(tmp_path, capsys):
    out = tmp_path / "baked"
    assert main(["bake", str(WAVE), "--out", str(out), "--target", "posix"]) == 0
    printed = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "player.c", "player.h", "posix_main.c",
                                                     "show_data.c"]
    total = int(re.search(r"show data: (\d+) bytes, (\d+) bytes per servo-minute", printed).group(1))
    stream = re.search(r"STREAM\[(\d+)\]", (out / "show_data.c").read_text()).group(1)
    assert total == int(stream)  # the printed total is the bytes of the streams in show_data.c
    per_minute = int(re.search(r"(\d+) bytes per servo-minute", printed).group(1))
    assert per_minute == round(total / 3 / (651 * 0.01 / 60))  # 3 servos, 651 ticks at 100 Hz
    assert f"cc -std=c99 -Wall -Wextra -Werror -O2 -o {out / 'puppetrig_show'} {out / 'player.c'}" in printed
    assert "puppetrig emulate" in printed


@pytest.mark.parametrize("target", ["opencr", "esp32"])
def test_bake_for_a_board_writes_an_arduino_sketch(target, tmp_path, capsys):
    out = tmp_path / target
    assert main(["bake", str(WAVE), "--out", str(out), "--target", target, "--trigger", "pin:4", "--loop"]) == 0
    sketch = out / "puppetrig_show"
    assert sorted(p.name for p in sketch.iterdir()) == ["player.c", "player.h", "puppetrig_show.ino", "show_data.c"]
    data = (sketch / "show_data.c").read_text()
    assert "PR_TRIGGER_PIN, 4, 1," in data  # trigger pin 4, looped
    assert "Arduino IDE" in (out / "README.md").read_text()


def test_a_show_too_big_for_the_flash_is_refused_and_nothing_written(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(generate.FLASH_FOR_DATA, "opencr", 100)
    out = tmp_path / "baked"
    assert main(["bake", str(WAVE), "--out", str(out), "--target", "opencr"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("wave.yaml: the baked show takes") and "opencr" in err[0]
    assert not out.exists()


def test_a_rig_show_mismatch_is_refused_as_check_refuses_it(tmp_path, capsys):
    head = str(ROOT / "configs" / "rigs" / "head.yaml")
    assert main(["check", str(WAVE), "--rig", head]) == 2
    refused_by_check = capsys.readouterr().err
    assert main(["bake", str(WAVE), "--rig", head, "--out", str(tmp_path / "baked")]) == 2
    assert capsys.readouterr().err == refused_by_check
    assert not (tmp_path / "baked").exists()


@pytest.mark.parametrize("args, start", [
    (["--trigger", "button"], "--trigger: 'button' is not a trigger"),
    (["--trigger", "pin:3"], "--trigger: a pin trigger needs a board"),
])
def test_bad_flags_are_one_line(args, start, tmp_path, capsys):
    assert main(["bake", str(WAVE), "--out", str(tmp_path / "b"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(start)


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    file = tmp_path / "file"
    file.write_text("x")
    assert main(["bake", str(WAVE), "--out", str(file)]) == 2
    assert capsys.readouterr().err.startswith(f"--out: {file}: is a file")


def test_a_show_with_a_jaw_from_its_sound_bakes(tmp_path, capsys):
    """configs/shows/talk.yaml keys its jaw from its audio (`tracks: {jaw: {from_audio: ...}}`): bake loads
    shows as the other commands do (controller/cli/shows.py), so the jaw is made from the sound and baked."""
    out = tmp_path / "talk"
    assert main(["bake", str(ROOT / "configs" / "shows" / "talk.yaml"), "--out", str(out)]) == 0
    sizes = dict(re.findall(r"^  (\w+): (\d+) bytes$", capsys.readouterr().out, flags=re.M))
    assert int(sizes["jaw"]) > 10 * int(sizes["eyes_pan"])  # the jaw moves with the speech; the eyes hold
