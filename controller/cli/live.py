"""`puppetrig live RIG`: the live desk (a web page), OSC and MIDI inputs, and a status line.

All of them drive one `LiveController`, so every command passes the same safety layer. The desk
is served on --host:--http-port (viser); the same token guards the desk and OSC.

A show with `audio:` (--show) plays its sound on this machine's default output or `--audio-device` when the
desk's button or OSC /play starts it (`controller.live.sound`: from its first frame, the show's frames follow the
sound's clock; anything that interrupts the show mutes it). No sound device: one warning line, and the shows
play silent (a rehearsal goes on); a named --audio-device that is not there is an error (exit 2).
"""

from __future__ import annotations

import logging
import shutil
import sys
import time

from controller.cli.audio_options import add_audio_arguments, list_audio_devices
from controller.cli.backends import add_backend_arguments

STATUS_EVERY_S = 1.0


def add_live_parser(sub) -> None:
    live = sub.add_parser(
        "live", help="puppeteer a rig live: a browser desk, OSC and MIDI",
        description="Puppeteer a rig live: a desk in the browser (sliders, the skinned shell, poses, STOP, "
                    "torque per joint, alarms, teach mode) at http://HOST:HTTP_PORT/, joint targets from OSC "
                    "(/puppetrig/joint/<name> <deg>, /puppetrig/pose <name>, /puppetrig/play <show>, "
                    "/puppetrig/stop, /puppetrig/resume) and MIDI control change, every tick through the "
                    "safety limits. With no input for --input-timeout seconds, or no desk page open, the "
                    "puppet holds. Ctrl-C or SIGTERM applies the rig's on_stop (exit 130 / 143).")
    live.add_argument("rig", nargs="?", help="the rig YAML file")
    add_backend_arguments(live)
    live.add_argument("--show", metavar="FILE",
                      help="a show file: its poses and the show itself are offered on the desk and to OSC; "
                           "teach mode saves into it (created on the first save; the old one kept as FILE.bak)")
    live.add_argument("--http-port", type=int, default=8080,
                      help="the desk's port (default 8080; 0: any free port; the next free one if taken)")
    live.add_argument("--no-desk", action="store_true", help="no web desk: OSC and MIDI only")
    live.add_argument("--osc-port", type=int, default=9000, help="UDP port for OSC (default 9000; 0: any free)")
    live.add_argument("--host", default="127.0.0.1",
                      help="address to listen on (default 127.0.0.1); any other host without --token gets a "
                           "generated token, printed at start")
    live.add_argument("--token", help="required on every desk page load and websocket (?token=...) and as every "
                                      "OSC message's first argument")
    live.add_argument("--input-timeout", type=float, default=0.5, metavar="S",
                      help="hold the present pose after S seconds without input (default 0.5)")
    live.add_argument("--midi-map", metavar="FILE", help="YAML map of MIDI control changes onto joints")
    live.add_argument("--midi-in", metavar="NAME", help="with --midi-map: the MIDI input port to open")
    live.add_argument("--quiet", action="store_true", help="no status line")
    add_audio_arguments(live, "play the shows silent (no sound device is opened)")
    live.set_defaults(func=cmd_live)


def cmd_live(args) -> int:
    import secrets

    from kinematics import ConfigError, load_rig

    from controller.backend import BackendError
    from controller.cli.backends import make_backend
    from controller.live.controller import LiveController
    from controller.live.inputs import LOOPBACK_HOSTS, OscInput, load_midi_map, open_midi_input
    from controller.safety import StartRefused
    from controller.player import EXIT_FAULT, EXIT_START_REFUSED, StopSignals
    from controller.cli.shows import load_show_for_cli as load_show  # makes from_audio tracks

    if args.list_audio_devices:
        return list_audio_devices()
    if args.rig is None:
        raise ConfigError(["live: give the rig YAML file (puppetrig live RIG)"])
    rig = load_rig(args.rig)
    if rig.n_joints == 0:
        raise ConfigError([f"{rig.path.name}: bones: the rig has no joints, so there is nothing to move"])
    for flag, port in (("--osc-port", args.osc_port), ("--http-port", args.http_port)):
        if not 0 <= port <= 65535:
            raise ConfigError([f"{flag}: {port} must be 0..65535"])
    if not args.input_timeout > 0:
        raise ConfigError([f"--input-timeout: {args.input_timeout:g} must be a positive number of seconds"])
    if args.midi_in and not args.midi_map:
        raise ConfigError(["--midi-in: needs --midi-map FILE to know which control moves which joint"])
    from pathlib import Path

    if args.show and not args.no_desk:  # teach mode saves into it: a bad path is told now, not at the first save
        from controller.cli.outputs import check_output

        check_output("--show", args.show, suffixes=(".yaml", ".yml"), example=f"{rig.name}-taught.yaml")
    shows = {}
    if args.show and (Path(args.show).exists() or args.no_desk):
        show = load_show(args.show, rig=rig)
        shows[show.name] = show
    poses = dict(next(iter(shows.values())).poses) if shows else {}
    midi_map = load_midi_map(args.midi_map, rig) if args.midi_map else None
    token = args.token
    if token is None and args.host not in LOOPBACK_HOSTS:
        token = secrets.token_urlsafe(12)
        print(f"live: listening on {args.host}, which is not loopback: token {token} "
              "(in the desk's URL, and as every OSC message's first argument)", flush=True)

    from controller.live.sound import load_tracks

    tracks = {} if args.no_audio else load_tracks(shows)  # decoded now: a bad sound file moves nothing (exit 2)
    backend = make_backend(args.backend, rig, port=args.port, baudrate=args.baud)
    controller = LiveController(rig, backend, input_timeout_s=args.input_timeout, poses=poses)
    controller.shows.update(shows)
    osc = OscInput(controller, host=args.host, port=args.osc_port, token=token)
    midi_port = desk = None
    signals = StopSignals()
    controller.sound, playback = live_sound(args, tracks, rig)
    cli_log = CliLog(f"live {rig.name}").__enter__()  # to the end: closing the bus may warn too
    try:
        with signals:
            try:
                controller.open()
            except StartRefused as exc:
                print(str(exc), file=sys.stderr)
                return EXIT_START_REFUSED
            except BackendError as exc:  # the port, a missing servo, a latched error: nothing was sent
                print(f"live {rig.name}: not started: {exc}", file=sys.stderr)
                return EXIT_FAULT
            osc.start()
            if args.midi_in:
                midi_port = open_midi_input(args.midi_in, controller, midi_map)
            controller.start()
            if not args.no_desk:
                from controller.live.desk import Desk

                desk = Desk(controller, host=args.host, port=args.http_port, token=token,
                            show_path=args.show, load_show=load_show).start()
                print(f"live {rig.name}: desk at {desk.url}", flush=True)
            print(f"live {rig.name}: {args.backend} at {rig.control_rate_hz:g} Hz; OSC on {args.host}:{osc.port}"
                  f"{' (token required)' if token else ''}; Ctrl-C stops", flush=True)
            if not args.quiet:
                print(f"live {rig.name}: " + STATUS_LEGEND.format(every=STATUS_EVERY_S), flush=True)
            next_status = time.monotonic() + STATUS_EVERY_S
            while signals.signum is None and controller.running:
                time.sleep(0.05)
                if not args.quiet and time.monotonic() >= next_status:
                    next_status += STATUS_EVERY_S
                    print(status_line(controller, osc), flush=True)
    finally:
        if desk is not None:
            desk.close()
        if midi_port is not None:
            midi_port.close()
        osc.close()
        try:
            controller.close()
        finally:
            if playback is not None:
                playback.close()
            cli_log.__exit__(None, None, None)
    if playback is not None and playback.error:
        print(f"live {rig.name}: the sound failed while playing: {playback.error}", file=sys.stderr)
    if controller.fault:
        print(f"live {rig.name}: stopped: {controller.fault}", file=sys.stderr)
        return EXIT_FAULT
    print(f"live {rig.name}: ended; servos left in {backend.stopped_with or 'unknown state'}", flush=True)
    return 0 if signals.signum is None else 128 + signals.signum


def live_sound(args, tracks: dict, rig):
    """(`LiveSound`, its playing `Playback`) for `tracks` (show name -> `Soundtrack`); (None, None) with none
    (--no-audio, no show with sound), or when the default output will not open (warned: the shows play silent)."""
    from kinematics import ConfigError

    from controller.live.sound import Channel, LiveSound

    if not tracks:
        if args.audio_device is not None and not args.no_audio:
            print(f"live {rig.name}: no show with `audio:`; --audio-device is not used", file=sys.stderr)
        return None, None
    from controller.audio.device import NULL, Playback

    first = next(iter(tracks.values()))
    channel = Channel(first.rate, first.channels)
    try:
        playback = Playback(channel, device=args.audio_device, on_fault=rig.on_fault, what="the shows' sound")
        playback.__enter__()
    except ConfigError as exc:
        if args.audio_device is not None and args.audio_device.strip().lower() != NULL:
            raise  # an output asked for by name that is not there: a typo to fix, not a silent show
        why = exc.problems[0].split("; ")[0]  # the device's problem, without play's hints
        print(f"live {rig.name}: {why}; the shows play silent (--list-audio-devices lists outputs)",
              file=sys.stderr, flush=True)
        return None, None
    print(f"live {rig.name}: shows play their sound on {playback.name}", flush=True)
    return LiveSound(playback.clock, channel, tracks, rig.dt), playback


#: Printed once before the first status line: what its fields mean.
STATUS_LEGEND = ("status every {every:g} s: show time, mode (and the show playing); inputs taken / ignored "
                 "(a joint held by hand, a stop) / "
                 "rejected (not a number) / clamped (outside the joint's range); then joints as "
                 "present>target in degrees, the furthest from their targets first")
STATUS_WIDTH = 100  # where the terminal's width is unknown (a pipe, a log file)


def status_line(controller, osc=None, width: int | None = None) -> str:
    """One line that fits `width` columns (the terminal's): mode, input counts, the joints furthest from
    their targets as present>target degrees (as many as fit, "+N" for the rest), alarms in short."""
    import numpy as np

    s = controller.state()
    width = width or shutil.get_terminal_size((STATUS_WIDTH, 24)).columns
    mode = s.mode + (" hold(watchdog)" if s.watchdog and s.mode == "live" else "")
    if s.playing:
        sound = getattr(controller, "sound", None)
        mode += f" playing {s.playing}" + (" with sound" if sound is not None and sound.playing else "")
    head = f"t={s.t_s:.1f}s {mode} in {s.inputs}/{s.ignored}/{s.rejected}/{s.clamped}"
    if osc is not None and (osc.counts["refused"] or osc.counts["bad"]):
        head += f" osc refused {osc.counts['refused']} bad {osc.counts['bad']}"
    if s.late_ticks:
        head += f" late {s.late_ticks}"
    tail = ""
    if s.alarms:
        first, text = next(iter(s.alarms.items()))
        tail = f" ALARM {len(s.alarms)}: {first}: {text}"
    names = controller.rig.joint_names
    present, target = np.degrees(s.present), np.degrees(s.target)
    order = np.argsort(-np.abs(present - target), kind="stable")
    room = width - len(head) - len(" |") - min(len(tail), 40)  # an alarm keeps 40 columns
    parts: list[str] = []
    for rank, j in enumerate(order):
        part = f" {names[j]} {present[j]:.1f}>{target[j]:.1f}"
        more = f" +{len(order) - rank - 1}" if rank < len(order) - 1 else ""
        if sum(map(len, parts)) + len(part) + len(more) > room:
            parts.append(f" +{len(order) - rank}")
            break
        parts.append(part)
    line = head + " |" + "".join(parts) if parts else head
    line += tail
    return line if len(line) <= width else line[:width - 1] + "…"


class CliLog(logging.Handler):
    """The library's warnings as the command's own lines on stderr ("live arm3: ..."), not Python's
    "WARNING:controller.live.tally:..." form; installed on the ``controller`` and ``sim`` loggers for a run."""

    def __init__(self, prefix: str, loggers=("controller", "sim")):
        super().__init__(logging.WARNING)
        self.prefix, self._loggers, self._saved = prefix, [logging.getLogger(n) for n in loggers], []

    def emit(self, record: logging.LogRecord) -> None:
        try:
            print(f"{self.prefix}: {record.getMessage()}", file=sys.stderr, flush=True)
        except Exception:
            self.handleError(record)

    def __enter__(self) -> CliLog:
        for logger in self._loggers:
            self._saved.append((logger, logger.propagate))
            logger.addHandler(self)
            logger.propagate = False
        return self

    def __exit__(self, *exc) -> None:
        for logger, propagate in self._saved:
            logger.removeHandler(self)
            logger.propagate = propagate
        self._saved.clear()
