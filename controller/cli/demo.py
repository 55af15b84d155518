"""`make demo`: what a new puppeteer sees first, every step a command they can run themselves.

1. check every example rig and print its bone table;
2. check the wave show and preflight it on the simulated puppet, with a plot;
3. play it on the simulated puppet (MuJoCo), logging every tick;
4. preview the arm's skinned shell through the show: a contact sheet;
5. DQS beside LBS on the twist show, at its largest wrist twist (the candy wrapper against DQS), and where LBS
   stretches (red) and compresses (blue) the skin there (``strain.png``);
6. show-bible stills of arm3, the head and the hero, the head's sneer (the lip servo curling the upper lip in its
   cage, painted by strain) and the hero's first blink frame by frame (small PNGs, also into ``docs/``);
7. export the show as a skinned, animated glTF (opens in Blender or any glTF viewer).
Outputs go to ``out/``. It ends with the command for the live desk, which needs a browser.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from controller.cli import main as puppetrig
from controller.show import load_show
from kinematics.files import atomic_path

ROOT = Path(__file__).resolve().parents[2]  # the repository: controller/cli/demo.py is two folders down
CONFIGS = ROOT / "configs"
OUT = ROOT / "out"
DOCS = ROOT / "docs"

#: The stills: (PNG name, show, show time s, what it shows). Times are the moments a puppeteer would pick:
#: the arm raised mid-wave, the head's held surprise (jaw open, brows up), the hero presenting its right hand.
STILLS = (
    ("arm3.png", "wave.yaml", 2.0, "arm3 raised, mid-wave"),
    ("head.png", "expressions.yaml", 1.5, "the head surprised: brows up, jaw open"),
    ("hero.png", "bow.yaml", 2.6, "the hero presenting its right hand"),
)
STILL_SIZE = "480x360"
BLINK_TIMES = "4.2,4.27,4.34,4.45"  # performance.yaml's first blink: open, closing, shut (4.34 s), open again
COMPARE_SIZE = "400x300"  # per panel: the DQS | LBS picture is two panels wide


def largest_twist(show_path: Path, joint: str, step_s: float = 0.01) -> float:
    """The show time (s, to 0.01 s) of the largest |angle| of `joint`: the moment LBS pinches most."""
    show = load_show(show_path)
    times = np.arange(0.0, show.duration + step_s / 2, step_s)
    angles = show.sample(times)[:, show.rig.joint_index(joint)]
    return round(float(times[int(np.argmax(np.abs(angles)))]), 2)


def _to_docs(name: str) -> None:
    """Copy out/NAME into docs/, whole or not at all (the README shows docs/)."""
    with atomic_path(DOCS / name) as tmp:
        shutil.copyfile(OUT / name, tmp)


def _run(*args: str) -> int:
    shown = [str(Path(a).relative_to(ROOT)) if a.startswith(str(ROOT)) else a for a in args]
    print(f"\n$ puppetrig {' '.join(shown)}", flush=True)
    return puppetrig(list(args))


def main() -> int:
    OUT.mkdir(exist_ok=True)
    for rig in sorted((CONFIGS / "rigs").glob("*.yaml")):
        if status := _run("check", str(rig)):
            return status
    DOCS.mkdir(exist_ok=True)
    shows = CONFIGS / "shows"
    wave, twist = str(shows / "wave.yaml"), shows / "twist.yaml"
    peak = largest_twist(twist, "wrist")
    steps = [
        ("check", wave, "--sim", "--plot", str(OUT / "preflight-wave.png")),
        ("play", wave, "--backend", "sim", "--log", str(OUT / "wave-sim.csv")),
        ("preview", wave, "--sheet", "6", "--size", "320x240", "--out", str(OUT / "wave-sheet.png")),
        ("preview", str(twist), "--at", f"{peak:g}", "--compare", "lbs", "--size", COMPARE_SIZE,
         "--out", str(OUT / "twist-dqs-lbs.png")),
        ("preview", str(twist), "--at", f"{peak:g}", "--method", "lbs", "--strain", "--size", STILL_SIZE,
         "--out", str(OUT / "strain.png")),
        *(("preview", str(shows / show), "--at", f"{t:g}", "--size", STILL_SIZE, "--out", str(OUT / png))
          for png, show, t, _ in STILLS),
        # the head's sneer: the lip servo curls the upper lip inside its cage, painted by strain
        ("preview", str(shows / "expressions.yaml"), "--at", "4.2", "--strain", "--camera", "front",
         "--size", STILL_SIZE, "--out", str(OUT / "head-sneer.png")),
        # the first blink of the hero's 20 s performance, frame by frame, framed on its face
        ("preview", str(shows / "performance.yaml"), "--sheet-times", BLINK_TIMES, "--focus", "head",
         "--camera", "front", "--size", "240x180", "--out", str(OUT / "blink.png")),
        ("preview", wave, "--quiet", "--out", str(OUT / "wave.glb")),
    ]
    for step in steps:
        if status := _run(*step):
            return status
    pictures = ["twist-dqs-lbs.png", "strain.png", *(png for png, *_ in STILLS), "head-sneer.png", "blink.png"]
    for name in pictures:
        _to_docs(name)
    written = ", ".join(f"out/{name}" for name in ("preflight-wave.png", "wave-sim.csv", "wave-sheet.png",
                                                      *pictures, "wave.glb"))
    print(f"\nthe wrist twists most at t = {peak:g} s: out/twist-dqs-lbs.png shows LBS pinching, DQS not")
    print("out/strain.png: where LBS compresses (blue) and stretches (red) the skin there")
    print(f"copied {', '.join(pictures)} into docs/ for the README")
    print(f"\nwrote {written}")
    print("\nnext, the live desk in your browser (the simulated puppet, its poses and teach mode):\n"
          "  .venv/bin/puppetrig live configs/rigs/arm3.yaml --backend sim --show out/taught.yaml")
    return 0


if __name__ == "__main__":
    sys.exit(main())
