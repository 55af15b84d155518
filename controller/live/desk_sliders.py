"""The desk's joint sliders: a puppeteer's move taken as it arrives, and the desk's own slider updates
(following a pose move, OSC, a stop) that never undo it.

Data form: slider values are joint degrees; per joint j (rig joint order) a move sequence number,
``_move_seq[j]`` (moves begun) and ``_applied_seq[j]`` (moves handed to the controller).

Why (issue 15): viser sets a slider's value on its event loop when the page's message arrives, and a
plain ``on_update`` callback then runs later in viser's thread pool and reads ``handle.value``. If the
desk's 20 Hz sync ran in between, it wrote the old target back into the slider, the callback read that
old value, the joint never moved and the page's slider jumped back (about 1 move in 50 on a busy
machine). Thread-pool callbacks could also apply two quick moves out of order. So:

- the slider's callback is a coroutine, which viser runs on its event loop straight after setting the
  value, with no await in between: the value it reads is the one the page sent. It numbers the move and
  queues it to one worker thread (``puppetrig-desk-moves``) that calls ``controller.set_joint`` in
  arrival order, so the loop never waits for the controller;
- the sync runs on the event loop too (scheduled from the refresh thread), so it cannot interleave with
  a move's arrival. It leaves a slider alone when its joint has a move the state it was given cannot
  reflect (begun before that state was read but not yet applied, or begun since), or when the puppeteer
  moved it within `SLIDER_QUIET_S` (a drag in progress).

`SliderPanel` is mixed into `controller.live.desk.Desk`: it uses the desk's ``controller``, ``rig``,
``server`` and ``counts``.
"""

from __future__ import annotations

import logging
import math
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

log = logging.getLogger(__name__)

SLIDER_QUIET_S = 0.5     # a slider the puppeteer moved this recently is not moved by the desk


class SliderPanel:
    """The joint sliders' moves and sync, for `Desk`."""

    def _init_sliders(self) -> None:
        self._sliders: dict[int, object] = {}
        self._moved_at: dict[int, float] = {}
        self._move_seq: dict[int, int] = {}
        self._applied_seq: dict[int, int] = {}
        self._sync_pending = False
        self._moves = ThreadPoolExecutor(max_workers=1, thread_name_prefix="puppetrig-desk-moves")
        self.counts.update(slider_moves=0, slider_syncs=0)

    def _close_sliders(self) -> None:
        self._moves.shutdown(wait=True, cancel_futures=False)

    def _watch_slider(self, slider, j: int) -> None:
        async def moved(event) -> None:  # a coroutine: viser runs it on its loop as the value arrives
            self._slider_moved(event, j)

        slider.on_update(moved)
        self._sliders[j] = slider

    def _slider_moved(self, event, j: int) -> None:
        """On viser's event loop: take the page's value now and queue it for the controller."""
        if event.client is None:  # the desk itself set it (the sync)
            return
        value = float(event.target.value)
        seq = self._move_seq[j] = self._move_seq.get(j, 0) + 1
        self._moved_at[j] = time.monotonic()
        self.counts["slider_moves"] += 1
        try:
            self._moves.submit(self._apply_move, j, value, seq)
        except RuntimeError:  # the desk is closing: the move goes nowhere, as the page does
            self._applied_seq[j] = seq

    def _apply_move(self, j: int, value: float, seq: int) -> None:
        try:
            self.controller.set_joint(self.rig.joints[j].name, value)
        except Exception:  # a move must not kill the worker; the log says why
            log.exception("desk: slider move of %s failed", self.rig.joints[j].name)
        finally:
            self._applied_seq[j] = seq

    def _sync_sliders(self, force: bool = False) -> None:
        """Move sliders to the targets where something other than the slider changed them (a pose).

        Any thread: the state is read here, the sliders are written on viser's event loop. force : also
        the sliders moved within `SLIDER_QUIET_S` (a page just connected), never one with a move in flight.
        """
        if self.server is None or (self._sync_pending and not force):
            return
        applied = dict(self._applied_seq)  # before the state: a move applied by now is in it
        targets = np.degrees(np.asarray(self.controller.state().target, dtype=float))
        self._sync_pending = True
        try:
            self.server.get_event_loop().call_soon_threadsafe(self._sync_on_loop, targets, applied, force)
        except RuntimeError:  # the server's loop has closed: the desk is closing
            self._sync_pending = False

    def _sync_on_loop(self, targets: np.ndarray, applied: dict[int, int], force: bool) -> None:
        self._sync_pending = False
        self.counts["slider_syncs"] += 1
        now = time.monotonic()
        for j, slider in self._sliders.items():
            if self._move_seq.get(j, 0) != applied.get(j, 0):  # a move the targets cannot reflect
                continue
            if not force and now - self._moved_at.get(j, -math.inf) < SLIDER_QUIET_S:
                continue
            value = round(float(targets[j]), 1)
            if abs(slider.value - value) > 0.05:
                slider.value = float(np.clip(value, slider.min, slider.max))
