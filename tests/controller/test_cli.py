"""The CLI as a user runs it: exit codes and one-line errors, no tracebacks."""

import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["arm3", "head", "hero"])
def test_check_prints_bone_table(name, capsys):
    assert main(["check", str(ROOT / "configs" / "rigs" / f"{name}.yaml")]) == 0
    out = capsys.readouterr().out
    assert f"rig {name}:" in out
    assert "XL" in out or "XM" in out


def test_check_bad_rig_exits_2_with_one_line_per_problem(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text((ROOT / "configs/rigs/arm3.yaml").read_text().replace("range_deg: [-10, 135]", "range_deg: [30, 10]"))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["bad.yaml: bones[2].joint.range_deg: min 30 is above max 10"]


def test_console_script_help_and_no_traceback(tmp_path):
    exe = Path(sys.executable).with_name("puppetrig")
    out = subprocess.run([exe, "--help"], capture_output=True, text=True, check=True).stdout
    assert "check" in out
    bad = tmp_path / "syntax.yaml"
    bad.write_text("name: [\n")
    run = subprocess.run([exe, "check", str(bad)], capture_output=True, text=True)
    assert run.returncode == 2
    assert "Traceback" not in run.stderr and run.stderr.startswith("syntax.yaml: line ")


def test_check_show_prints_keys_duration_and_demands(capsys):
    assert main(["check", str(ROOT / "configs" / "shows" / "wave.yaml")]) == 0
    out = capsys.readouterr().out
    assert "show wave on rig arm3: 6.5 s, 3 tracks" in out
    assert "wrist: 0 s: 0 min_jerk, 1.5 s: 0 min_jerk, 2 s: 35 min_jerk" in out.replace("\n", " ").replace("  ", " ")
    assert "it plays as written" in out


def test_check_show_flags_what_safety_will_slow(capsys):
    assert main(["check", str(ROOT / "configs" / "shows" / "conversation.yaml")]) == 0
    out = capsys.readouterr().out
    assert "eyes_pan: asks 2200 deg/s at t=2.19 s, over its 600; the safety layer will slow it" in out


def test_fast_is_refused_for_servos_that_move_in_real_time(capsys):
    assert main(["play", str(ROOT / "configs" / "shows" / "wave.yaml"), "--backend", "mock", "--fast"]) == 2
    assert capsys.readouterr().err.startswith("--fast: only with --backend dry or sim")


# --- commands are registered without importing their modules (issue 12) ------------------------------------

#: What `puppetrig check` must not pay for: the physics, meshes, the desk, the JIT, the emulator, glTF, the SDK.
HEAVY = ("mujoco", "trimesh", "viser", "numba", "pygltflib", "dynamixel_sdk", "sim", "skin_preview",
         "controller.gltf", "controller.live", "controller.calibration", "controller.dynamixel.bus")


def _modules_after(argv: list[str]) -> set[str]:
    code = ("import sys; from controller.cli import main; status = main(sys.argv[1:]); "
            "print('\\n'.join(sorted(sys.modules))); sys.exit(status)")
    run = subprocess.run([sys.executable, "-c", code, *argv], cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return set(run.stdout.split())


@pytest.mark.parametrize("target", ["configs/rigs/arm3.yaml", "configs/shows/wave.yaml"])
def test_check_imports_nothing_heavy(target):
    modules = _modules_after(["check", target])
    heavy = sorted(m for m in modules if any(m == h or m.startswith(h + ".") for h in HEAVY))
    assert heavy == []
    ours = {m for m in modules if m.split(".")[0] == "controller"}
    assert ours <= {"controller", "controller.cli", "controller.cli.check", "controller.cli.show_report",
                    "controller.cli.shows", "controller.show", "controller.interpolate",
                    "controller.bezier", "controller.show_moves", "controller.show_channels"}, sorted(ours)


def test_top_level_help_lists_every_command_importing_none():
    from controller.cli import COMMANDS

    code = ("import sys, contextlib, io; from controller.cli import main\n"
            "out = io.StringIO()\n"
            "with contextlib.redirect_stdout(out):\n"
            "    try: main(['--help'])\n"
            "    except SystemExit: pass\n"
            "print(out.getvalue()); print('MODULES', ' '.join(sorted(sys.modules)))")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    text, modules = run.stdout.split("MODULES")
    listed = {line.split()[0] for line in text.splitlines() if line.startswith("    ") and line.strip()}
    assert set(COMMANDS) <= listed
    assert not [m for m in modules.split() if m.startswith("controller.cli.")]


@pytest.mark.parametrize("command", ["check", "play", "preview", "weights", "live", "calibrate", "import", "scan",
                                     "reboot", "emulate", "sim"])
def test_every_command_has_its_own_help(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    assert f"usage: puppetrig {command}" in capsys.readouterr().out


# --- bad paths and bad input: one line, exit 2, before anything runs (issue 15) -----------------------------------

SHOWS, RIGS = ROOT / "configs" / "shows", ROOT / "configs" / "rigs"


def _one_line_exit_2(argv, capsys) -> str:
    assert main([str(a) for a in argv]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in captured.err, captured.err
    return err[0]


@pytest.mark.parametrize("flag,argv", [
    ("--log", ["play", SHOWS / "wave.yaml", "--backend", "mock", "--log", "{out}/x.csv"]),
    ("--out", ["preview", SHOWS / "wave.yaml", "--out", "{out}/x.png"]),
    ("--plot", ["check", SHOWS / "wave.yaml", "--sim", "--plot", "{out}/x.png"]),
    ("OUT", ["sim", "export", RIGS / "arm3.yaml", "{out}/x.xml"]),
    ("--out", ["weights", RIGS / "arm3.yaml", "--out", "{out}/x.npz"]),
    ("--out", ["import", "{out}/../model.glb", "--out", "{out}/sub"]),
    ("--show", ["live", RIGS / "arm3.yaml", "--backend", "mock", "--show", "{out}/taught.yaml"]),
], ids=["play", "preview", "check", "sim-export", "weights", "import", "live-teach"])
def test_every_output_path_is_checked_before_the_run(tmp_path, capsys, flag, argv):
    """Regression (issue 15): `play --log DIR/missing/x.csv` crashed with a traceback and exit 1 after the
    servos had started; the others named no flag or no path. Now: the flag, the path, exit 2, nothing made."""
    missing = tmp_path / "missing"
    argv = [str(a).format(out=missing) for a in argv]
    line = _one_line_exit_2(argv, capsys)
    path = next(a for a in argv if a.startswith(str(missing)) and a != f"{missing}/../model.glb")
    assert line.startswith(f"{flag}: {path}: folder {missing}") and "does not exist" in line
    assert list(tmp_path.iterdir()) == []


def test_log_path_that_is_a_folder_or_the_show_is_refused(tmp_path, capsys):
    show = tmp_path / "wave.yaml"
    show.write_text((SHOWS / "wave.yaml").read_text().replace("../rigs/", f"{RIGS}/"))
    line = _one_line_exit_2(["play", show, "--backend", "dry", "--log", tmp_path], capsys)
    assert line.startswith(f"--log: {tmp_path}: is a folder")
    line = _one_line_exit_2(["play", show, "--backend", "dry", "--log", show], capsys)
    assert line.startswith(f"--log: {show}: is an input of this command")
    assert show.read_text().startswith("name: wave") or "wave" in show.read_text()


def test_import_out_inside_a_file_names_the_file(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    line = _one_line_exit_2(["import", tmp_path / "m.glb", "--out", tmp_path / "afile" / "sub"], capsys)
    assert line == f"--out: {tmp_path / 'afile' / 'sub'}: {tmp_path / 'afile'} is a file, not a folder"


def test_check_reports_every_problem_of_a_rig_at_once(tmp_path, capsys):
    text = (RIGS / "arm3.yaml").read_text()
    text = text.replace("length: 0.20", "length: .nan", 1).replace("model: XL430-W250", "model: XL430-W25")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert any("length: must be a finite number" in line for line in err)
    assert sum("unknown servo model 'XL430-W25'" in line for line in err) == text.count("model: XL430-W25") == 3


def test_check_reports_every_problem_of_a_show_at_once(tmp_path, capsys):
    show = tmp_path / "bad.yaml"
    show.write_text(f"name: bad\nrig: {RIGS / 'arm3.yaml'}\ntracks:\n"
                    "  elbow: {keys: [[0, 0], [1, .nan], [2, 300]]}\n  elbo: {keys: [[0, 0]]}\n")
    assert main(["check", str(show)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert [line.split(": ")[1] for line in err] == ["tracks.elbow.keys[1].deg", "tracks.elbo", "tracks.elbow.keys[2]"]


@pytest.mark.parametrize("content,says", [
    (b"", "bad.yaml: (top level): the file is empty"),
    (b"# a show, one day\n", "bad.yaml: (top level): the file is empty"),
    (b"- elbow\n", "bad.yaml: (top level): neither a rig nor a show"),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "bad.yaml: not a text file"),
    (b"name: arm\nbones: []\n", "bad.yaml: bones: empty; a rig needs at least one bone"),
    (b"nmae: arm\nbones: [{name: b, length: 0.1}]\n", "bad.yaml: nmae: unknown key; did you mean 'name'?"),
])
def test_check_says_one_clear_line(tmp_path, capsys, content, says):
    """Regression (issue 15): an empty show was told "a rig is a mapping", empty bones leaked pydantic's
    wording, a binary file raised UnicodeDecodeError's, a misspelled key cost a second "missing" line."""
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(content)
    line = _one_line_exit_2(["check", bad], capsys)
    assert line.startswith(says)
    assert "List should have" not in line and "codec" not in line


def test_check_refuses_options_it_would_ignore(capsys):
    """Regression (issue 15): `check SHOW --plot` without --sim and `check RIG --sim` did nothing, silently."""
    line = _one_line_exit_2(["check", SHOWS / "wave.yaml", "--plot", "x.png"], capsys)
    assert line.startswith("--plot: draws the preflight of a show; add --sim")
    assert not Path("x.png").exists()
    line = _one_line_exit_2(["check", RIGS / "arm3.yaml", "--sim"], capsys)
    assert line.startswith("--sim: preflights a show; arm3.yaml is a rig")
    line = _one_line_exit_2(["check", RIGS / "arm3.yaml", "--rig", RIGS / "head.yaml"], capsys)
    assert line.startswith("--rig: the rig to check a show against; arm3.yaml is a rig")


# --- a backend that cannot open (issue 15) ---------------------------------------------------------------------
def _not_started(argv, capsys) -> str:
    """`play` that could not open its backend: exit 4 (a bus fault), one line on stderr, no progress bar drawn
    and no claim about the servos' state (nothing was sent)."""
    assert main(argv) == 4
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "servos left in" not in lines[0]
    return lines[0]


def test_play_on_a_port_that_is_not_there_says_so_once(capsys):
    line = _not_started(["play", str(SHOWS / "wave.yaml"), "--backend", "dynamixel", "--port", "/dev/nonexistent"],
                        capsys)
    assert line == ("wave: not started: cannot open /dev/nonexistent: no such file or directory; is the U2D2 "
                    "plugged in? (`puppetrig scan` looks for servos)")


def test_play_on_a_servo_with_a_latched_error_names_it_and_the_reboot(capsys, monkeypatch):
    from sim.virtual_bus import VirtualBus

    monkeypatch.chdir(ROOT)
    show = "configs/shows/wave.yaml"
    with VirtualBus({1: "XL430-W250", 2: "XL430-W250", 3: "XL430-W250"}) as bus:
        bus.heat(1, 90)  # latched until a reboot
        line = _not_started(["play", show, "--backend", "dynamixel", "--port", bus.port], capsys)
    assert line == ("wave: not started: joint shoulder: servo 1 has a latched hardware error (overheating); "
                    "`puppetrig reboot configs/rigs/arm3.yaml --joint shoulder` clears it")
