"""Ctrl-C and SIGTERM never lie (issue 15): real `puppetrig` processes, real signals, one line, 130 / 143.

Each test waits until the command is demonstrably running (its first line, its progress bar on a terminal,
its temporary output file, or its input opened) before it signals, by polling with generous deadlines. A
signal goes to the process, or to its whole process group as a terminal's Ctrl-C and `timeout` send it.
"""

from __future__ import annotations

import os
import pty
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from ..kinematics.rigs import CONFIGS

EXE = Path(sys.executable).with_name("puppetrig")
ARM3 = CONFIGS / "rigs" / "arm3.yaml"
DEADLINE_S = 60.0  # generous: a loaded 2-core machine starts mujoco slowly
CODE = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a shell's background job would inherit it ignored


def _start(argv, cwd, stderr=subprocess.PIPE) -> subprocess.Popen:
    # PYTHONFAULTHANDLER: should one hang, SIGABRT prints where (see `_finish`)
    return subprocess.Popen([str(EXE), *map(str, argv)], cwd=cwd, stdout=subprocess.PIPE, stderr=stderr,
                            start_new_session=True, preexec_fn=_default_sigint,
                            env={**os.environ, "PYTHONFAULTHANDLER": "1"})


def _signal(proc: subprocess.Popen, sig: int, group: bool) -> None:
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)


def _finish(proc: subprocess.Popen, head: bytes = b"") -> tuple[str, str]:
    try:
        out, err = proc.communicate(timeout=DEADLINE_S)
    except subprocess.TimeoutExpired:
        where = _threads(proc.pid)
        proc.send_signal(signal.SIGABRT)  # PYTHONFAULTHANDLER: the Python stack of every thread, to stderr
        try:
            out, err = proc.communicate(timeout=DEADLINE_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        pytest.fail(f"still running {DEADLINE_S:g} s after the signal; threads: {where}; stderr: {err!r}")
    return out.decode(), head.decode(errors="replace") + (err or b"").decode(errors="replace")


def _threads(pid: int) -> list[str]:
    """Each thread of `pid`: its kernel wait channel and its pending and blocked signals (for a failure message)."""
    out = []
    for tid in sorted(os.listdir(f"/proc/{pid}/task")):
        task = Path(f"/proc/{pid}/task/{tid}")
        status = dict(line.split(":", 1) for line in (task / "status").read_text().splitlines() if ":" in line)
        out.append(f"{tid} {status['Name'].strip()} wchan={(task / 'wchan').read_text()} "
                   f"pnd={status['SigPnd'].strip()} blk={status['SigBlk'].strip()}")
    return out


def _read_until(fd: int, needle: bytes, proc: subprocess.Popen) -> bytes:
    """Bytes from `fd` up to and including `needle`; fails if the process ends or the deadline passes first."""
    seen, end = b"", time.monotonic() + DEADLINE_S
    while needle not in seen:
        left = end - time.monotonic()
        if left <= 0:
            proc.kill()
            pytest.fail(f"no {needle!r} within {DEADLINE_S:g} s: {seen!r}")
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            try:
                chunk = os.read(fd, 4096)
            except OSError:  # a pty whose other end closed
                chunk = b""
            if not chunk:
                pytest.fail(f"it ended before {needle!r} (exit {proc.wait()}): {seen!r}")
            seen += chunk
    return seen


def _poll(condition, proc: subprocess.Popen, what: str) -> None:
    end = time.monotonic() + DEADLINE_S
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"it ended (exit {proc.returncode}) before {what}: {proc.communicate()}")
        if time.monotonic() > end:
            proc.kill()
            pytest.fail(f"no {what} within {DEADLINE_S:g} s")
        time.sleep(0.01)  # polling, not synchronisation: the condition decides


def _one_line(err: str, command: str, sig: int) -> None:
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines[-1].startswith(f"{command}: interrupted by"), err
    assert signal.Signals(sig).name in lines[-1]


def _long_show(tmp_path: Path, seconds: float = 3600.0) -> Path:
    """An hour of slow elbow motion on arm3: far longer than any test waits, so the signal lands mid-run."""
    path = tmp_path / "long.yaml"
    path.write_text(yaml.safe_dump({"name": "long", "rig": str(ARM3), "tracks": {
        "elbow": {"interp": "linear", "keys": [[0, 0], [seconds, 40]]}}}))
    return path


# --- check --sim: the preflight stops, says where, and never passes ---------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("sig,group", [(signal.SIGINT, True), (signal.SIGTERM, False), (signal.SIGTERM, True)])
def test_interrupted_preflight_says_where_and_never_passes(tmp_path, sig, group):
    proc = _start(["check", _long_show(tmp_path), "--sim"], tmp_path)
    head = _read_until(proc.stderr.fileno(), b"Ctrl-C stops it", proc)  # the player runs, its stop is set
    _signal(proc, sig, group)
    out, err = _finish(proc, head)
    assert proc.returncode == CODE[sig], (out, err)
    assert "PASSED" not in out and "Traceback" not in err
    verdict = [line for line in out.splitlines() if "INTERRUPTED" in line]
    assert len(verdict) == 1 and "interrupted at t=" in verdict[0] and signal.Signals(sig).name in verdict[0]
    t = float(verdict[0].split("interrupted at t=")[1].split()[0])
    assert 0 <= t < 3600


@pytest.mark.slow
def test_interrupted_preflight_plot_is_titled_interrupted(tmp_path):
    from PIL import Image

    png = tmp_path / "pf.png"
    proc = _start(["check", _long_show(tmp_path), "--sim", "--plot", png], tmp_path)
    head = _read_until(proc.stderr.fileno(), b"Ctrl-C stops it", proc)
    _signal(proc, signal.SIGINT, group=True)
    out, err = _finish(proc, head)
    assert proc.returncode == 130, (out, err)
    with Image.open(png) as image:
        title = image.text["Title"]
    assert "interrupted at t=" in title and "passed" not in title.lower()


# --- preview: one line, 130 / 143, nothing half-written ---------------------------------------------------------

def _sweep(tmp_path: Path) -> Path:
    """A minute of elbow sweep: hundreds of frames to render, so a signal lands while they are."""
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump({"name": "sweep", "rig": str(ARM3), "tracks": {
        "elbow": {"interp": "linear", "keys": [[0, 0], [60, 120]]}}}))
    return path


def _gl_or_skip():
    from kinematics import load_rig
    from skin_preview.render import RenderOptions, ShellRenderer
    from skin_preview.shell import shell_for

    rig = load_rig(ARM3)
    try:
        ShellRenderer(rig, shell_for(rig), RenderOptions(width=16, height=16)).close()
    except RuntimeError as exc:
        pytest.skip(f"no offscreen OpenGL: {exc}")


@pytest.mark.slow
@pytest.mark.parametrize("sig,group", [(signal.SIGINT, True), (signal.SIGTERM, False)])
def test_preview_mp4_interrupted_while_writing_leaves_no_file(tmp_path, sig, group):
    pytest.importorskip("imageio_ffmpeg")
    _gl_or_skip()
    show = _sweep(tmp_path)
    out_path = tmp_path / "sweep.mp4"
    proc = _start(["preview", show, "--size", "64x48", "--fps", "30", "--out", out_path], tmp_path)
    # The MP4 streams to ffmpeg from the first frame: its temporary file beside the output means frames flow.
    _poll(lambda: any(p.name.startswith(".sweep.") for p in tmp_path.iterdir()), proc, "a temporary .mp4")
    _signal(proc, sig, group)  # the group: ffmpeg is stopped under the writer too
    out, err = _finish(proc)
    assert proc.returncode == CODE[sig], err
    _one_line(err, "preview", sig)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.yaml"]  # no output, no temporary file


@pytest.mark.slow
def test_preview_gif_ctrl_c_at_a_terminal(tmp_path):
    """At a terminal the progress bar is drawn once frames render; Ctrl-C there is one line, exit 130."""
    _gl_or_skip()
    show = _sweep(tmp_path)
    master, slave = pty.openpty()
    try:
        proc = _start(["preview", show, "--size", "64x48", "--fps", "10", "--out", tmp_path / "sweep.gif"],
                      tmp_path, stderr=slave)
        os.close(slave)
        slave = None
        head = _read_until(master, b"sweep.gif", proc)  # the progress bar's description: rendering has begun
        _signal(proc, signal.SIGINT, group=True)
        rest = b""
        while True:  # the terminal's output to the end (EOF, or EIO once the process has closed it)
            ready, _, _ = select.select([master], [], [], DEADLINE_S)
            try:
                chunk = os.read(master, 4096) if ready else b""
            except OSError:
                chunk = b""
            if not chunk:
                break
            rest += chunk
        assert proc.wait(DEADLINE_S) == 130
        proc.stdout.close()
    finally:
        os.close(master)
        if slave is not None:
            os.close(slave)
    text = (head + rest).decode(errors="replace")
    assert "Traceback" not in text and "preview: interrupted by Ctrl-C (SIGINT)" in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.yaml"]


# --- every command that moves no servo: the same, wherever the signal lands -------------------------------------

@pytest.mark.parametrize("argv,sig,group", [
    (["preview", "{input}", "--out", "{tmp}/v.npz"], signal.SIGINT, True),
    (["preview", "{input}", "--out", "{tmp}/v.glb"], signal.SIGTERM, False),
    (["check", "{input}"], signal.SIGTERM, True),
    (["weights", "{input}", "--out", "{tmp}/w.npz"], signal.SIGINT, False),
    (["sim", "export", "{input}", "{tmp}/m.xml"], signal.SIGTERM, False),
], ids=["preview-npz", "preview-glb", "check", "weights", "sim-export"])
def test_a_command_reading_its_input_stops_with_one_line(tmp_path, argv, sig, group):
    """The input is a FIFO: once the command has opened it, it is running (past its imports and checks).

    The test signals, then closes its end. A signal that lands while read() waits interrupts it; one that lands
    just before read() is noted by Python's C handler but acted on only once read() returns (CPython's own
    limit), which the close brings about at once: it stands for a regular file, whose read never waits.
    """
    fifo = tmp_path / "input.yaml"
    os.mkfifo(fifo)
    proc = _start([a.format(input=fifo, tmp=tmp_path) for a in argv], tmp_path)
    writer = []

    def opened() -> bool:  # a writer can open a FIFO without blocking only once a reader holds it
        try:
            writer.append(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            return False
        return True

    try:
        _poll(opened, proc, "the input opened")
        _signal(proc, sig, group)
    finally:
        for fd in writer:
            os.close(fd)
    out, err = _finish(proc)
    assert proc.returncode == CODE[sig], err
    _one_line(err, argv[0], sig)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["input.yaml"]
