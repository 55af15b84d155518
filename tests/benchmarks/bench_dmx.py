"""DMX out (issue 17): the cost of one frame from the player's tick, from looking up the channels' values to
sendto() on loopback. Art-Net (hand-written ArtDmx) and sACN (the `sacn` package's DataPacket encoder), for the
eye-LED show (glance_eyes, 3 channels in one universe) and a 4-universe patch of 512 channels. At the default 44
frames a second, a frame's cost times 44 is the share of one core that DMX takes."""

from __future__ import annotations

import socket
import tempfile
from pathlib import Path

from controller.dmx.artnet import ArtNetSender
from controller.dmx.e131 import SacnSender
from controller.dmx.output import DmxOutput
from controller.player import PlayReport
from controller.show import load_show

from tests.benchmarks.timing import fmt, median_seconds

ROOT = Path(__file__).resolve().parents[2]
FRAMES = 200  # a batch; the show's blocks are re-sampled on the way, as in a play


def _patch_show(folder: Path, universes: int, per_universe: int) -> Path:
    names = [f"c{u}_{a}" for u in range(1, universes + 1) for a in range(1, per_universe + 1)]
    tracks = "".join(f"  {n}: {{interp: linear, keys: [[0, 0], [{1 + i % 7}, 255], [9, 0]]}}\n"
                     for i, n in enumerate(names))
    channels = "".join(f"  {n}: {{universe: {n[1:].split('_')[0]}, address: {n.split('_')[1]}}}\n" for n in names)
    path = folder / "patch.yaml"
    path.write_text(f"name: patch\nrig: {ROOT / 'configs' / 'rigs' / 'head.yaml'}\ntracks:\n{tracks}"
                    f"channels:\n{channels}")
    return path


def _frame_cost(show, make_sender, sink) -> float:
    out = DmxOutput(show, make_sender(), rate_hz=1e6)  # every tick sends
    report = PlayReport()

    def batch():
        for _ in range(FRAMES):
            report.ticks += 1
            out.on_tick(report, (report.ticks % 900) * show.rig.dt)
        sink.setblocking(False)
        try:
            while True:
                sink.recv(2048)
        except BlockingIOError:
            pass

    try:
        return median_seconds(batch, repeat=7) / FRAMES
    finally:
        out.sender.close()


def run() -> list[tuple[str, str]]:
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
    sink.bind(("127.0.0.1", 0))
    host, port = sink.getsockname()
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        eyes = Path(folder) / "eyes.yaml"  # sACN has no universe 0: the same show on universe 1
        eyes.write_text((ROOT / "configs" / "shows" / "glance_eyes.yaml").read_text()
                        .replace("universe: 0", "universe: 1").replace("rig: ../rigs/", f"rig: {ROOT}/configs/rigs/"))
        shows = {"glance_eyes (3 channels, 1 universe)": load_show(eyes),
                 "patch (512 channels, 4 universes)": load_show(_patch_show(Path(folder), 4, 128))}
        for label, show in shows.items():
            for name, make in (("Art-Net", lambda: ArtNetSender(host, port)),
                               ("sACN", lambda: SacnSender(host, port))):
                cost = _frame_cost(show, make, sink)
                rows.append((f"{name}, {label}: one frame", f"{fmt(cost)} ({cost * 44:.1%} of a core at 44 Hz)"))
    sink.close()
    return rows
