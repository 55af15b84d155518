"""Latency of a live input to the goal packet on the bus: an OSC message over loopback UDP, and a
slider moved in a real headless Chromium on the desk, each 1,000 moves, on the mock backend
(dynamixel-sdk writing Protocol 2.0 to the virtual bus) with the live loop at the rig's 100 Hz.

A move's latency runs from just before it is sent (the OSC datagram; the browser key press) to
the end of the sync write of the first tick that steered by it, i.e. when the goal packet has been
handed to the serial port. Slider moves go one at a time (the next key waits for the previous
value to reach the desk), so a busy browser shows as latency, not as a queue. The loop is tick-driven (the safety limits are per tick), so about half
a tick (5 ms at 100 Hz) of it is the wait for the next tick: the figure to compare is that.
"""

from __future__ import annotations

import math
import shutil
import time

import numpy as np

from controller.live.desk import Desk
from controller.live.controller import LiveController
from controller.live.inputs import OscInput
from controller.clock import MonotonicClock
from kinematics import load_rig
from sim.mock_backend import MockBackend

from ..kinematics.rigs import CONFIGS

MOVES = 1000
GAP_S = 0.025  # between moves: a puppeteer's fast fader, and the previous move has landed
JOINT = 1      # arm3's elbow


class _Timed(MockBackend):
    """Stamps the end of each goal write."""

    def open(self):
        self.written = []
        super().open()

    def write_goals(self, angles):
        super().write_goals(angles)
        self.written.append(time.perf_counter())


class _Traced(LiveController):
    """Remembers the target each tick steered by, paired with the backend's write stamps."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.steered: list[float] = []

    def _next_target(self, now):
        target = super()._next_target(now)
        self.steered.append(float(target[JOINT]))
        return target


def _latencies(ctl, backend, sent: list[tuple[float, float]]) -> tuple[np.ndarray, int]:
    """Per move (t_sent, target rad): the first write after it whose tick steered by that target; and the
    number of moves no tick ever steered by (lost: never arrived, or overtaken by the next move within a
    tick). Targets are all distinct (`_targets`), so a lost move is never matched to a later one."""
    steered, written = np.array(ctl.steered), np.array(backend.written)
    n = min(len(steered), len(written))
    steered, written = steered[:n], written[:n]
    out, lost = [], 0
    for t_sent, target in sent:
        # OSC floats are float32: compare at their precision (targets are 1.7e-6 rad apart at least).
        hit = np.flatnonzero((written > t_sent) & (np.abs(steered - target) < 5e-7))
        if len(hit):
            out.append(written[hit[0]] - t_sent)
        else:
            lost += 1
    return np.array(out), lost


def _targets() -> np.ndarray:
    """Distinct targets, degrees: a zig-zag of 0.1 degree steps (the desk slider's step) plus 1e-4 degree a
    move, so no two moves ask for the same angle (a lost move must not be matched to a later one)."""
    k = np.arange(MOVES)
    return 30.0 + 0.1 * np.where((k // 50) % 2 == 0, k % 50, 50 - k % 50) + 0.0001 * k


def _session():
    rig = load_rig(CONFIGS / "rigs" / "arm3.yaml")
    backend = _Timed(rig, physics=False)
    ctl = _Traced(rig, backend, clock=MonotonicClock(), input_timeout_s=5.0)
    ctl.open()
    return rig, backend, ctl


def osc_latency() -> tuple[np.ndarray, int, int]:
    """Latencies (s) of the moves that reached the bus, moves lost, inputs the controller took."""
    from pythonosc.udp_client import SimpleUDPClient

    rig, backend, ctl = _session()
    try:
        ctl.start()
        with OscInput(ctl, host="127.0.0.1", port=0) as osc:
            client = SimpleUDPClient("127.0.0.1", osc.port)
            address = f"/puppetrig/joint/{rig.joint_names[JOINT]}"
            sent = []
            for deg in _targets():
                sent.append((time.perf_counter(), math.radians(float(deg))))
                client.send_message(address, float(deg))
                time.sleep(GAP_S)
            time.sleep(0.1)
        ctl.shutdown()
        return (*_latencies(ctl, backend, sent), ctl.state().inputs)
    finally:
        ctl.close()


def slider_latency() -> np.ndarray | None:
    chromium = shutil.which("chromium")
    if chromium is None:
        return None
    from playwright.sync_api import sync_playwright

    rig, backend, ctl = _session()
    desk = None
    try:
        ctl.start()
        desk = Desk(ctl, port=0, shell=False).start()
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, headless=True,
                                        args=["--no-sandbox", "--disable-gpu"])
            page = browser.new_page()
            page.goto(desk.url)
            slider = page.get_by_role("slider").nth(JOINT)
            slider.wait_for(timeout=30000)
            slider.focus()
            page.keyboard.press("Home")  # the bottom of the range; then 0.1 degree steps up, all distinct
            time.sleep(1.0)
            sent = []
            for k in range(MOVES):
                before = round(desk._sliders[JOINT].value, 1)
                t_press = time.perf_counter()
                page.keyboard.press("ArrowRight")
                # One move at a time, as a hand does: the next key waits until this one has landed,
                # so the figure is each move's own latency, not a queue behind a busy browser.
                deadline = t_press + 2.0
                while round(desk._sliders[JOINT].value, 1) == before and time.perf_counter() < deadline:
                    time.sleep(0.0005)
                after = round(desk._sliders[JOINT].value, 1)
                if after != before:
                    sent.append((t_press, after))
                else:  # the key was lost (a re-render took the focus): focus again, not counted
                    slider.focus()
                time.sleep(GAP_S)
            time.sleep(0.2)
            browser.close()
        ctl.shutdown()
        return _latencies(ctl, backend, [(t, math.radians(deg)) for t, deg in sent])[0]
    finally:
        if desk is not None:
            desk.close()
        ctl.close()


def bare_viser_latency(moves: int = 200) -> np.ndarray | None:
    """For scale: a key press on a lone viser slider to its server callback (no puppet, no desk)."""
    chromium = shutil.which("chromium")
    if chromium is None:
        return None
    import viser
    from playwright.sync_api import sync_playwright

    server = viser.ViserServer(port=0, verbose=False)
    slider = server.gui.add_slider("x", min=0, max=1000, step=0.1, initial_value=0)
    arrived: list[float] = []
    slider.on_update(lambda _: arrived.append(time.perf_counter()))
    out = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, headless=True,
                                        args=["--no-sandbox", "--disable-gpu"])
            page = browser.new_page()
            page.goto(f"http://127.0.0.1:{server.get_port()}/")
            handle = page.get_by_role("slider").first
            handle.wait_for(timeout=30000)
            handle.focus()
            time.sleep(1.0)
            for _ in range(moves):
                n, t_press = len(arrived), time.perf_counter()
                page.keyboard.press("ArrowRight")
                while len(arrived) == n and time.perf_counter() - t_press < 2.0:
                    time.sleep(0.0005)
                if len(arrived) > n:
                    out.append(arrived[n] - t_press)
                time.sleep(GAP_S)
            browser.close()
    finally:
        server.stop()
    return np.array(out)


def _row(name: str, lat: np.ndarray | None, moves: int | None = None) -> tuple[str, str]:
    if lat is None or len(lat) == 0:
        return name, "n/a (no chromium: `make browser` installs it)"
    ms = lat * 1e3
    return name, (f"median {np.median(ms):.2f} ms, p99 {np.percentile(ms, 99):.2f} ms, "
                  f"p99.9 {np.percentile(ms, 99.9):.2f} ms, max {ms.max():.1f} ms ({len(ms)} moves)")


def run() -> list[tuple[str, str]]:
    osc, lost, taken = osc_latency()
    slider = slider_latency()
    bare = bare_viser_latency()
    tick_ms = 10.0
    within = np.count_nonzero(osc * 1e3 <= 2 * tick_ms)
    return [_row("OSC message -> goal packet written (mock bus, 100 Hz loop)", osc),
            ("OSC moves on the bus within two control ticks", f"{within} of {len(osc)}"),
            ("OSC moves lost (no tick steered by them) / inputs the controller took",
             f"{lost} / {taken} of {MOVES} sent"),
            _row("desk slider key press (Chromium) -> goal packet written", slider),
            ("for scale: half a control tick (the mean wait for the next tick)", f"{tick_ms / 2:.2f} ms"),
            _row("for scale: a lone viser slider, key press -> server callback", bare)]


if __name__ == "__main__":
    for label, value in run():
        print(f"{label:<64} {value}")
