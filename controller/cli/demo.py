"""`make demo`: what a new puppeteer sees first, every step a command they can run themselves.

1. check every example rig and print its bone table;
2. check the wave show and preflight it on the simulated puppet, with a plot;
3. play it on the simulated puppet (MuJoCo), logging every tick;
4. preview the arm's skinned shell through the show: a contact sheet, and DQS beside LBS;
5. export the show as a skinned, animated glTF (opens in Blender or any glTF viewer).
Outputs go to ``out/``. It ends with the command for the live desk, which needs a browser.
"""

from __future__ import annotations

import sys
from pathlib import Path

from controller.cli import main as puppetrig

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
OUT = ROOT / "out"


def _run(*args: str) -> int:
    shown = [str(Path(a).relative_to(ROOT)) if a.startswith(str(ROOT)) else a for a in args]
    print(f"\n$ puppetrig {' '.join(shown)}", flush=True)
    return puppetrig(list(args))


def main() -> int:
    OUT.mkdir(exist_ok=True)
    for rig in sorted((CONFIGS / "rigs").glob("*.yaml")):
        if status := _run("check", str(rig)):
            return status
    wave = str(CONFIGS / "shows" / "wave.yaml")
    steps = [
        ("check", wave, "--sim", "--plot", str(OUT / "preflight-wave.png")),
        ("play", wave, "--backend", "sim", "--log", str(OUT / "wave-sim.csv")),
        ("preview", wave, "--sheet", "6", "--size", "320x240", "--out", str(OUT / "wave-sheet.png")),
        ("preview", wave, "--at", "1.5", "--compare", "lbs", "--skeleton", "--out", str(OUT / "wave-dqs-lbs.png")),
        ("preview", wave, "--quiet", "--out", str(OUT / "wave.glb")),
    ]
    for step in steps:
        if status := _run(*step):
            return status
    written = ", ".join(f"out/{name}" for name in ("preflight-wave.png", "wave-sim.csv", "wave-sheet.png",
                                                      "wave-dqs-lbs.png", "wave.glb"))
    print(f"\nwrote {written}")
    print("\nnext, the live desk in your browser (the simulated puppet, its poses and teach mode):\n"
          "  .venv/bin/puppetrig live configs/rigs/arm3.yaml --backend sim --show out/taught.yaml")
    return 0


if __name__ == "__main__":
    sys.exit(main())
