"""`puppetrig play SHOW`: the player from the command line, with a progress line.

A show with `audio:` plays its sound (miniaudio) on the default output or `--audio-device`, and the control
loop runs on that device's clock (`controller.audio.clock.AudioClock`), so motion and sound cannot drift apart.
The sound starts on the show's first frame, after the soft start, and stops with the motion (its end, Ctrl-C,
SIGTERM, a fault). `--no-audio` plays the motion on the system clock; `--fast` runs ignore the sound.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from controller.cli.audio_options import add_audio_arguments, list_audio_devices
from controller.cli.backends import add_backend_arguments, make_backend
from controller.cli.timecode_options import add_timecode_arguments, check_timecode_arguments, open_timecode
from controller.cli.dmx_options import add_dmx_arguments, chain_ticks, open_dmx, report_dmx

#: Held at the present pose before the soft start when sound plays: the device's buffer (30 ms) is already
#: rendered when the show is placed on it, and the clock has this long to settle on the device's rate.
AUDIO_LEAD_S = 0.1


def add_play_parser(sub) -> None:
    play = sub.add_parser("play", help="play a show on a backend",
                          description="Play a show: a soft start from the present pose to the show's first "
                                      "frame, then every tick through the safety limits to the backend. "
                                      "Ctrl-C or SIGTERM brakes to rest and applies the rig's on_stop.")
    play.add_argument("show", nargs="?", help="the show YAML file")
    play.add_argument("--rig", help="play on this rig instead of the show's `rig:`")
    add_backend_arguments(play)
    play.add_argument("--fast", action="store_true", help="simulated clock: no sleeping (simulation-only runs)")
    play.add_argument("--speed", type=float, default=1.0, help="play faster (2) or slower (0.5); default 1")
    play.add_argument("--from", dest="start", type=float, default=0.0, metavar="T", help="start at show time T s")
    play.add_argument("--to", dest="end", type=float, default=None, metavar="T", help="stop at show time T s")
    play.add_argument("--loops", type=int, default=1, metavar="N", help="play the show N times (default 1)")
    play.add_argument("--log", metavar="FILE", help="write one CSV row per tick (goal and present angles)")
    play.add_argument("--quiet", action="store_true", help="no progress line")
    add_audio_arguments(play, "play the motion without the show's sound, on the system clock (a machine with no "
                              "sound device)")
    add_dmx_arguments(play)
    add_timecode_arguments(play)
    play.set_defaults(func=cmd_play)


def cmd_play(args) -> int:
    from kinematics import ConfigError

    from controller.clock import MonotonicClock, SimulatedClock

    from controller.safety import StartRefused

    from controller.player import EXIT_START_REFUSED, Player, PlayOptions
    from controller.cli.shows import load_show_for_cli as load_show  # makes from_audio tracks

    if args.list_audio_devices:
        return list_audio_devices()
    if args.show is None:
        raise ConfigError(["play: give the show YAML file to play (puppetrig play SHOW)"])
    if args.log is not None:  # before anything is opened: a bad path must not cost a run, or move a servo
        from controller.cli.outputs import check_output

        check_output("--log", args.log, inputs=[p for p in (args.show, args.rig) if p], in_place=True)
    show = load_show(args.show, rig_path=args.rig)
    if show.rig.n_joints == 0:
        raise ConfigError([f"{show.rig.path.name}: bones: the rig has no joints, so there is nothing to play"])
    if args.speed <= 0 or not math.isfinite(args.speed):
        raise ConfigError([f"--speed: {args.speed:g} must be a positive number"])
    if args.fast and args.backend not in ("dry", "sim"):
        raise ConfigError([f"--fast: only with --backend dry or sim; {args.backend} servos move in real time, "
                           "so a simulated clock would send them a show faster than they can follow"])
    if args.loops < 1:
        raise ConfigError([f"--loops: {args.loops} must be 1 or more"])
    total = show.duration * args.loops
    end = total if args.end is None else args.end
    if not 0 <= args.start <= end <= total + 1e-9:
        raise ConfigError([f"--from/--to: {args.start:g}..{end:g} s must lie within the show's 0..{total:g} s"])
    check_timecode_arguments(args, show)
    soundtrack = _soundtrack(args, show)  # decoded before anything opens: a bad file moves nothing
    dmx = open_dmx(args, show)  # a bad --dmx is exit 2 before anything moves
    # No sound device, or a timecode port that cannot open: exit 2, nothing moved.
    with _playback(args, soundtrack, show.rig) as playback, open_timecode(args, show) as timecode:
        options = PlayOptions(speed=args.speed, start_s=args.start, end_s=end, loops=args.loops,
                              lead_s=AUDIO_LEAD_S if playback else 0.0)
        backend = make_backend(args.backend, show.rig, port=args.port, baudrate=args.baud)
        clock = playback.clock if playback else SimulatedClock() if args.fast else MonotonicClock()
        progress = None if args.quiet else _Progress(show, end)
        player = Player(show, backend, clock=clock, options=options, log_path=args.log,
                        on_tick=chain_ticks(dmx and dmx.on_tick, timecode.on_tick,
                                            progress.update if progress else None),
                        show_time=timecode.source,
                        on_show_start=soundtrack.start_at if playback else None,
                        on_show_end=soundtrack.mute if playback else None)
        try:
            with progress or _nothing(), dmx or _nothing():  # the channels' on_stop frame however it ends
                report = player.run()
        except StartRefused as exc:
            print(str(exc), file=sys.stderr)
            return EXIT_START_REFUSED
    if report.fault and not report.opened:  # the port, the servos or their errors refused: no goal was sent
        print(f"{show.name}: not started: {report.fault}", file=sys.stderr)
        return report.exit_code
    if playback and playback.error:
        print(f"{show.name}: the sound failed while playing: {playback.error}", file=sys.stderr)
    for fault in report.faults:
        print(f"{show.name}: fault, played on: {fault}", file=sys.stderr)
    if report.fault:
        print(f"{show.name}: stopped: {report.fault}", file=sys.stderr)
    how = ("stopped by a fault" if report.fault else
           f"stopped: {report.master_stopped}" if report.master_stopped else
           "stopped by signal %d" % report.stopped_by if report.stopped_by else "finished")
    report_dmx(show, dmx)
    print(f"{show.name}: {how} at show time {report.show_time_s:.2f} s; {report.ticks} ticks "
          f"({report.soft_start_ticks} soft start), {report.late_ticks} late, {report.skipped_ticks} skipped, "
          f"{report.limited_ticks} limited by safety; servos left in {backend.stopped_with or 'unknown state'}")
    return report.exit_code


def _soundtrack(args, show):
    """The show's decoded sound when this run plays it (None: a silent show, --no-audio, --fast)."""
    from kinematics import ConfigError

    if show.audio is None or args.no_audio or args.fast:
        if args.audio_device is not None and show.audio is None:
            print(f"{show.name}: has no `audio:`; --audio-device is not used", file=sys.stderr)
        return None
    if args.speed != 1:
        raise ConfigError([f"--speed: {args.speed:g}: a show with sound plays at speed 1 (the sound cannot "
                           "follow); add --no-audio to play the motion alone at another speed"])
    from controller.audio.soundtrack import load_soundtrack

    return load_soundtrack(show, loops=args.loops)


def _playback(args, soundtrack, rig):
    """The soundtrack playing on its device (a context manager), or a null context for a silent run."""
    if soundtrack is None:
        return _nothing(None)
    from controller.audio.device import Playback

    return Playback(soundtrack, device=args.audio_device, on_fault=rig.on_fault,
                    what=f"{Path(args.show).name}'s audio")


class _nothing:
    def __init__(self, value=None):
        self.value = value

    def __enter__(self):
        return self.value

    def __exit__(self, *exc):
        return False


class _Progress:
    """A rich progress line: show time, tick rate and late ticks, refreshed a few times a second. Drawn from the
    first tick on: a backend that fails to open leaves its one line, not a bar that never moved."""

    def __init__(self, show, end_s: float):
        self._name, self._total = show.name, max(end_s, 1e-9)
        self._progress = self._task = None
        self._last = 0.0
        self._ticks_then, self._wall_then = 0, time.monotonic()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self._progress is None:
            return False
        self._progress.update(self._task, completed=self._total if exc[0] is None else None)
        return self._progress.__exit__(*exc)

    def _start(self) -> None:
        from rich.progress import BarColumn, Progress, TextColumn

        self._progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                                  TextColumn("{task.fields[status]}"), transient=False)
        self._task = self._progress.add_task(self._name, total=self._total, status="soft start")
        self._progress.__enter__()
        self._wall_then = time.monotonic()  # the rate from the first tick on, not from before the open

    def update(self, report, show_t: float) -> None:
        if self._progress is None:
            self._start()
        now = time.monotonic()
        if now - self._last < 0.1:
            return
        rate = (report.ticks - self._ticks_then) / max(now - self._wall_then, 1e-9)
        self._ticks_then, self._wall_then, self._last = report.ticks, now, now
        self._progress.update(self._task, completed=max(show_t, 0.0),
                              status=f"t={show_t:6.2f} s  {rate:6.0f} ticks/s  late {report.late_ticks}")
