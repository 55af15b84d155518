"""Build and drive the baked player's C code from tests: the system C compiler, or a skip that says why.

`compile_c(sources, out, includes)` builds one executable with the flags the bake prints
(``-std=c99 -Wall -Wextra -Werror``); `Harness` keeps tests/bake/harness.c running and sends it a batch of
command lines at a time (one process launch for thousands of cases).
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
C_DIR = ROOT / "controller" / "bake" / "c"
HARNESS = Path(__file__).with_name("harness.c")
CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-O2")


def compiler() -> str:
    """The C compiler's path; the calling test skips when there is none."""
    cc = shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler (cc) on this machine: the baked player's C core cannot be built here")
    return cc


def compile_c(sources, out: Path, includes=(), flags=CFLAGS) -> Path:
    """Build `out` from the C `sources`; a failed build fails the test with the compiler's message."""
    command = [compiler(), *flags, *(f"-I{i}" for i in includes), "-o", str(out), *map(str, sources)]
    result = subprocess.run(command, capture_output=True, text=True, check=False)
    assert result.returncode == 0, f"{' '.join(command)}\n{result.stderr}"
    return out


def build_harness(folder: Path) -> Path:
    return compile_c([HARNESS, C_DIR / "player.c"], folder / "harness", includes=[C_DIR])


class Harness:
    """The compiled harness: `ask(lines)` sends them all, returns one answer line each."""

    def __init__(self, path: Path):
        self.path = path

    def ask(self, lines: list[str]) -> list[str]:
        result = subprocess.run([str(self.path)], input="\n".join(lines) + "\n", capture_output=True, text=True,
                                timeout=120, check=False)
        assert result.returncode == 0, result.stderr
        answers = result.stdout.splitlines()
        assert len(answers) == len(lines)
        return answers
