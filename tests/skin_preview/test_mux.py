"""The MP4 preview hears the show (issue 13): an AAC stream of the video's length, aligned with the frames.

Everything is measured from the file with ffmpeg itself (imageio-ffmpeg's binary): its stream listing, and the
pictures and sound decoded to raw bytes, so the test does not trust the writer's own bookkeeping.
"""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
import yaml

pytest.importorskip("imageio_ffmpeg")

from skin_preview.images import write_frames, write_mp4  # noqa: E402
from skin_preview.mux import ffmpeg_exe  # noqa: E402

from ..kinematics.rigs import CONFIGS  # noqa: E402

FPS = 25
RATE = 48000


def _streams(path) -> str:
    """ffmpeg's description of the file (its stderr for `-i FILE` with no output)."""
    return subprocess.run([ffmpeg_exe(), "-hide_banner", "-i", str(path)], capture_output=True, text=True).stderr


def _decoded_audio(path, rate=RATE) -> np.ndarray:
    raw = subprocess.run([ffmpeg_exe(), "-v", "error", "-i", str(path), "-map", "0:a:0", "-f", "f32le", "-ac", "1",
                          "-ar", str(rate), "pipe:1"], capture_output=True, check=True).stdout
    return np.frombuffer(raw, dtype="<f4")


def _decoded_gray(path, w, h) -> np.ndarray:
    raw = subprocess.run([ffmpeg_exe(), "-v", "error", "-i", str(path), "-map", "0:v:0", "-f", "rawvideo",
                          "-pix_fmt", "gray", "-fps_mode", "passthrough", "pipe:1"],
                         capture_output=True, check=True).stdout
    return np.frombuffer(raw, dtype=np.uint8).reshape(-1, h, w)


def _flash_and_click(n_frames=50, flash=20, w=64, h=48):
    """Black frames with one white frame at `flash`, and sound that is silent but for a tone from the same time."""
    frames = np.zeros((n_frames, h, w, 3), dtype=np.uint8)
    frames[flash] = 255
    n = round(n_frames / FPS * RATE)
    t = np.arange(n) / RATE
    sound = np.where(t >= flash / FPS, 0.5 * np.sin(2 * np.pi * 1000 * t), 0.0).astype(np.float32)
    return frames, np.stack([sound, sound], axis=1)


def test_mp4_carries_the_sound_for_the_length_of_the_video_and_in_step_with_it(tmp_path):
    frames, sound = _flash_and_click()
    out = tmp_path / "flash.mp4"
    assert write_mp4(out, iter(frames), FPS, audio=(sound, RATE)) == 50
    listing = _streams(out)
    assert re.search(r"Stream #0:\d.*Video: h264", listing)
    assert re.search(r"Stream #0:\d.*Audio: aac.*48000 Hz, stereo", listing), listing
    audio = _decoded_audio(out)
    assert abs(audio.size / RATE - 50 / FPS) <= 1 / FPS  # the right length, to within a frame
    gray = _decoded_gray(out, 64, 48)
    assert gray.shape[0] == 50
    t_flash = int(np.argmax(gray.mean(axis=(1, 2)))) / FPS
    t_click = int(np.argmax(np.abs(audio) > 0.1)) / RATE
    assert abs(t_click - t_flash) <= 1 / FPS, (t_flash, t_click)
    assert not [p for p in tmp_path.iterdir() if p.name != "flash.mp4"]  # no temporary file left behind


def test_mp4_without_sound_has_no_audio_stream_and_a_gif_refuses_sound(tmp_path):
    from kinematics import ConfigError

    frames, sound = _flash_and_click(n_frames=5, flash=2)
    write_frames(tmp_path / "quiet.mp4", iter(frames), FPS)
    assert "Audio:" not in _streams(tmp_path / "quiet.mp4")
    with pytest.raises(ConfigError, match="has no sound"):
        write_frames(tmp_path / "loud.gif", iter(frames), FPS, audio=(sound, RATE))
    assert not (tmp_path / "loud.gif").exists()


@pytest.mark.slow
def test_preview_of_a_show_with_audio_muxes_it_on_the_show_timeline(tmp_path, capsys):
    import soundfile

    from controller.cli import main

    rate = 16000
    t = np.arange(rate) / rate
    soundfile.write(tmp_path / "beep.wav", (0.5 * np.sin(2 * np.pi * 440 * t)).astype(np.float32), rate)
    show = {"name": "beep", "rig": str(CONFIGS / "rigs" / "arm3.yaml"),
            "audio": {"file": "beep.wav", "offset_s": 0.4, "gain_db": -6},
            "tracks": {"elbow": {"interp": "linear", "keys": [[0, 0], [2.0, 90]]}}}
    (tmp_path / "beep.yaml").write_text(yaml.safe_dump(show))
    code = main(["preview", str(tmp_path / "beep.yaml"), "--size", "48x32", "--fps", "10", "--quiet",
                 "--out", str(tmp_path / "beep.mp4")])
    if code == 2 and "offscreen" in capsys.readouterr().err:
        pytest.skip("no offscreen OpenGL")
    assert code == 0
    audio = _decoded_audio(tmp_path / "beep.mp4", rate=rate)
    assert abs(audio.size / rate - 21 / 10) <= 1 / 10  # 21 frames at 10 fps: 0 .. 2.0 s and the last frame's 0.1
    loud = np.flatnonzero(np.abs(audio) > 0.05)
    assert abs(loud[0] / rate - 0.4) <= 1 / 10 and abs(loud[-1] / rate - 1.4) <= 1 / 10
    assert np.abs(audio).max() == pytest.approx(0.5 * 10 ** (-6 / 20), abs=0.03)


def test_preview_of_a_show_with_a_bad_sound_file_is_one_line_and_writes_nothing(tmp_path, capsys):
    from controller.cli import main

    (tmp_path / "noise.wav").write_text("not a sound file\n")
    show = {"name": "bad", "rig": str(CONFIGS / "rigs" / "arm3.yaml"), "audio": {"file": "noise.wav"},
            "tracks": {"elbow": {"keys": [[0, 0], [1.0, 10]]}}}
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(show))
    assert main(["preview", str(tmp_path / "bad.yaml"), "--out", str(tmp_path / "bad.mp4")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bad.yaml: audio.file: ") and "noise.wav" in err[0]
    assert not (tmp_path / "bad.mp4").exists()
