"""The Arduino sketches the bake writes (OpenCR, ESP32), compiled and linked on the host against stub headers
(tests/bake/arduino_stub: the Arduino API the sketches call, doing nothing) with the C core and the show data.

What this proves: the sketches are valid C++ against the cores' API as they declare it, and link with the C99
core through player.h's extern "C". What it cannot: the boards' UART timing, the direction pin's turnaround,
the OpenCR DXL power switch and pin numbers, the flash and RAM use on the chips (a board and its core's
toolchain are needed for those)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from controller.cli import main
from tests.bake.cbuild import CFLAGS, compiler

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
STUB = Path(__file__).with_name("arduino_stub")


@pytest.mark.parametrize("target", ["opencr", "esp32"])
def test_sketch_compiles_and_links_on_the_host(target, tmp_path, capsys):
    cc = compiler()
    cxx = shutil.which("c++")
    if cxx is None:
        pytest.skip("no C++ compiler (c++) on this machine: the Arduino sketches cannot be compiled here")
    out = tmp_path / target
    assert main(["bake", str(ROOT / "configs" / "shows" / "wave.yaml"), "--out", str(out), "--target", target,
                 "--trigger", "pin:4"]) == 0
    sketch = out / "puppetrig_show"
    objects = []
    for source in ("player.c", "show_data.c"):
        objects.append(tmp_path / f"{source}.o")
        run([cc, *CFLAGS, "-c", "-o", str(objects[-1]), str(sketch / source)])
    objects.append(tmp_path / "sketch.o")
    run([cxx, "-std=c++11", "-Wall", "-Wextra", "-Werror", f"-I{STUB}", f"-I{sketch}", "-x", "c++", "-c",
         "-o", str(objects[-1]), str(sketch / "puppetrig_show.ino")])
    binary = tmp_path / "sketch"
    run([cxx, "-std=c++11", f"-I{STUB}", "-o", str(binary), str(STUB / "main.cpp"), *map(str, objects)])
    assert subprocess.run([str(binary)], timeout=30, check=False).returncode == 0  # setup() runs against the stubs


def run(command):
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    assert result.returncode == 0, f"{' '.join(command)}\n{result.stderr}"


def test_core_builds_for_a_cortex_m7_with_no_floating_point(tmp_path, capsys):
    """OpenCR's STM32F746 (a Cortex-M7), built as its core would, with the float ABI soft: any float or double
    in the core would call a libgcc float helper (__aeabi_fadd, __aeabi_d2iz, ...); only 64-bit integer division
    may be left. Skips without an ARM cross compiler (Debian: gcc-arm-none-eabi)."""
    gcc = shutil.which("arm-none-eabi-gcc")
    if gcc is None:
        pytest.skip("no arm-none-eabi-gcc on this machine: the core's Cortex-M7 build is not checked here")
    out = tmp_path / "baked"
    assert main(["bake", str(ROOT / "configs" / "shows" / "wave.yaml"), "--out", str(out), "--target", "opencr"]) == 0
    sketch = out / "puppetrig_show"
    for source in ("player.c", "show_data.c"):
        run([gcc, "-std=c99", "-ffreestanding", "-mcpu=cortex-m7", "-mthumb", "-mfloat-abi=soft", "-Os", "-Wall",
             "-Wextra", "-Werror", "-c", "-o", str(tmp_path / f"{source}.o"), str(sketch / source)])
    nm = shutil.which("arm-none-eabi-nm") or "arm-none-eabi-nm"
    undefined = subprocess.run([nm, "-u", str(tmp_path / "player.c.o")], capture_output=True, text=True,
                               check=True).stdout.split()
    assert set(undefined) - {"U"} <= {"__aeabi_ldivmod", "__aeabi_uldivmod"}, undefined
