"""`play`'s timecode options: chase a master (--chase mtc|osc), or be one (--send-mtc, --send-osc).

--chase SOURCE          mtc[:PORT] (MIDI Timecode from a MIDI input; PORT a name, part of one, or virtual:NAME)
                        or osc[:[HOST:]PORT] (/puppetrig/time, /puppetrig/stop, /cue/<n>/start|stop over UDP;
                        default 0.0.0.0:9000; port 0 picks a free one, printed on stderr)
--offset S              show time = timecode - S (and timecode = show time + S for --send-*)
--freewheel S           play on through a silent master this long, then stop (default 1 s)
--lock-frames N         messages in a row that agree before the show follows (default 4)
--cue N=SECONDS         /cue/N/start jumps to timecode SECONDS and runs on (repeatable)
--send-mtc PORT         send the show's clock as MTC to a MIDI output (--mtc-rate 24|25|29.97df|30, default 25)
--send-osc HOST:PORT    send /puppetrig/time every tick (or --osc-rate HZ) and /puppetrig/stop at the end

Exit status 5: the chased master stopped (silent past --freewheel, or /puppetrig/stop) before the show's end;
the servos braked to rest and the rig's on_stop applied.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field

DEFAULT_OSC_PORT = 9000
MTC_RATES = ("24", "25", "29.97df", "30")


def add_timecode_arguments(parser) -> None:
    from controller.timecode.chase import FREEWHEEL_S, LOCK_FRAMES

    group = parser.add_argument_group("timecode", "chase a show-control master, or be one")
    group.add_argument("--chase", metavar="SOURCE",
                       help="follow a master: mtc[:PORT] (MIDI Timecode) or osc[:[HOST:]PORT] "
                            f"(/puppetrig/time; default port {DEFAULT_OSC_PORT}; 0: a free port, printed)")
    group.add_argument("--offset", type=float, default=0.0, metavar="S",
                       help="show time = timecode - S (with --send-*: timecode = show time + S); default 0")
    group.add_argument("--freewheel", type=float, default=FREEWHEEL_S, metavar="S",
                       help=f"play on through a silent master this long, then stop (default {FREEWHEEL_S:g} s)")
    group.add_argument("--lock-frames", type=int, default=LOCK_FRAMES, metavar="N",
                       help=f"messages in a row that agree before the show follows (default {LOCK_FRAMES})")
    group.add_argument("--cue", action="append", default=[], metavar="N=SECONDS",
                       help="with --chase osc: /cue/N/start jumps to timecode SECONDS (repeatable)")
    group.add_argument("--send-mtc", metavar="PORT", help="send the show's clock as MIDI Timecode to this output "
                                                         "(a name, part of one, or virtual:NAME)")
    group.add_argument("--mtc-rate", choices=MTC_RATES, default="25", help="--send-mtc's frame rate (default 25)")
    group.add_argument("--send-osc", metavar="HOST:PORT", help="send /puppetrig/time to HOST:PORT over UDP")
    group.add_argument("--osc-rate", type=float, metavar="HZ", help="--send-osc this many times a second "
                                                                   "(default: every control tick)")


@dataclass(frozen=True)
class ChaseSource:
    kind: str                 # "mtc" or "osc"
    port: str | None = None   # mtc: the MIDI port; osc: unused
    host: str = "0.0.0.0"
    udp_port: int = DEFAULT_OSC_PORT


def parse_chase(text: str) -> ChaseSource:
    """--chase's value, or a ConfigError naming what is allowed."""
    from kinematics import ConfigError

    kind, _, rest = text.partition(":")
    if kind == "mtc":
        return ChaseSource("mtc", port=rest or None)
    if kind == "osc":
        host, _, port = rest.rpartition(":")
        return ChaseSource("osc", host=host or "0.0.0.0", udp_port=_udp_port("--chase", text, port, default=True))
    raise ConfigError([f"--chase: {text!r}: give mtc[:PORT] or osc[:[HOST:]PORT]"])


def _udp_port(option: str, text: str, port: str, default: bool = False) -> int:
    from kinematics import ConfigError

    if not port and default:
        return DEFAULT_OSC_PORT
    if not port.isdigit() or int(port) > 65535:
        raise ConfigError([f"{option}: {text!r}: the port must be a number 0..65535"])
    return int(port)


def parse_cues(values: list[str]) -> dict[str, float]:
    from kinematics import ConfigError

    cues = {}
    for value in values:
        number, _, seconds = value.partition("=")
        try:
            t = float(seconds)
        except ValueError:
            t = math.nan
        if not number or "/" in number or not math.isfinite(t):
            raise ConfigError([f"--cue: {value!r}: give N=SECONDS (the cue number and its timecode in seconds)"])
        cues[number] = t
    return cues


def check_timecode_arguments(args, show) -> None:
    """Refuse combinations a chase cannot play, before anything opens (exit 2, nothing moved)."""
    from kinematics import ConfigError

    problems = []
    for name, value in (("--offset", args.offset), ("--freewheel", args.freewheel)):
        if not math.isfinite(value):
            problems.append(f"{name}: {value:g} must be a number of seconds")
    if not args.freewheel > 0:
        problems.append(f"--freewheel: {args.freewheel:g} must be more than 0 s")
    if args.lock_frames < 1:
        problems.append(f"--lock-frames: {args.lock_frames} must be 1 or more")
    if args.osc_rate is not None and not (args.osc_rate > 0 and math.isfinite(args.osc_rate)):
        problems.append(f"--osc-rate: {args.osc_rate:g} must be a positive number of messages a second")
    if args.chase is not None:
        source = parse_chase(args.chase)
        for flag, bad in (("--fast", args.fast), ("--speed", args.speed != 1), ("--from", args.start != 0)):
            if bad:
                problems.append(f"{flag}: not with --chase (the master sets the show's time and speed)")
        if show.audio is not None and not args.no_audio:
            problems.append(f"--chase: {show.name} has sound, which cannot follow a master; add --no-audio")
        if args.cue and source.kind != "osc":
            problems.append("--cue: only with --chase osc (cue messages are OSC)")
    elif args.cue:
        problems.append("--cue: only with --chase osc")
    parse_cues(args.cue)
    if args.send_osc is not None:
        host, _, port = args.send_osc.rpartition(":")
        if not host:
            problems.append(f"--send-osc: {args.send_osc!r}: give HOST:PORT")
        else:
            _udp_port("--send-osc", args.send_osc, port)
    if problems:
        raise ConfigError(problems)


@dataclass
class Timecode:
    """What `play` hands the player: the show-time source (None: its own schedule) and the masters' tick hook."""

    source: object | None = None
    masters: list = field(default_factory=list)

    @property
    def on_tick(self) -> Callable | None:
        """The masters' on_tick(report, show_t), or None when this run sends no timecode."""
        return _chained(*(master.on_tick for master in self.masters))


@contextmanager
def open_timecode(args, show):
    """The chase and master ports of `args` open (a `Timecode`); a port that cannot open: exit 2, nothing moved.
    The masters say stop when the block ends (the show ended, stopped or failed)."""
    from kinematics import ConfigError

    timecode = Timecode()
    with ExitStack() as stack:
        try:
            if args.chase is not None:
                timecode.source = _open_chase(stack, args, parse_chase(args.chase))
            if args.send_mtc is not None:
                timecode.masters.append(_open_mtc_master(stack, args))
            if args.send_osc is not None:
                timecode.masters.append(_open_osc_master(stack, args))
        except OSError as exc:  # the port is taken, no MIDI system, no such port
            raise ConfigError([f"{show.name}: {exc}"]) from None
        for master in timecode.masters:
            stack.callback(master.close)
        yield timecode


def _open_chase(stack: ExitStack, args, source: ChaseSource):
    from controller.clock import MonotonicClock
    from controller.timecode.chase import Chaser

    chaser = Chaser(lock_frames=args.lock_frames, freewheel_s=args.freewheel, offset_s=args.offset)
    clock = MonotonicClock()  # the player's, by its time base: --chase runs on the system clock
    if source.kind == "osc":
        from controller.timecode.osc import OscChase

        try:
            port = stack.enter_context(OscChase(chaser, clock, source.host, source.udp_port, parse_cues(args.cue)))
        except OSError as exc:
            raise OSError(f"--chase {args.chase}: cannot listen on {source.host}:{source.udp_port}: "
                          f"{exc.strerror or exc}") from None
        host, bound = port.address
        print(f"chasing OSC time on {host}:{bound}", file=sys.stderr, flush=True)
    else:
        from controller.timecode.midi import MtcChase

        port = stack.enter_context(MtcChase(chaser, clock, source.port))
        print(f"chasing MTC on MIDI input {port.name}", file=sys.stderr, flush=True)
    return chaser


def _open_mtc_master(stack: ExitStack, args):
    from controller.timecode.master import MtcMaster
    from controller.timecode.midi import MidiSender

    sender = stack.enter_context(MidiSender(args.send_mtc))
    print(f"sending MTC ({args.mtc_rate} fps) to MIDI output {sender.name}", file=sys.stderr, flush=True)
    return MtcMaster(sender, rate=args.mtc_rate, offset_s=args.offset)


def _open_osc_master(stack: ExitStack, args):
    from controller.timecode.master import OscMaster
    from controller.timecode.osc import OscSender

    host, _, port = args.send_osc.rpartition(":")
    return OscMaster(OscSender(host, int(port)), rate_hz=args.osc_rate, offset_s=args.offset)


def _chained(*hooks: Callable | None) -> Callable | None:
    """One on_tick(report, show_t) calling each hook given (None: none given)."""
    hooks = tuple(h for h in hooks if h is not None)
    if not hooks:
        return None
    if len(hooks) == 1:
        return hooks[0]

    def on_tick(report, show_t: float) -> None:
        for hook in hooks:
            hook(report, show_t)

    return on_tick
