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
                    "controller.show", "controller.interpolate", "controller.bezier"}, sorted(ours)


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
