"""The DMX side of `play` and `check`: ``--dmx artnet[:HOST[:PORT]] | sacn[:HOST[:PORT]]``, ``--dmx-rate HZ``,
the output that the player's tick drives (`controller.dmx.output.DmxOutput`), and the channel table `check` prints.

``artnet`` alone broadcasts to 255.255.255.255 (Art-Net 4 would rather unicast to the node: give its address);
``sacn`` alone multicasts each universe to its group 239.255.hi.lo; ``sacn:HOST`` unicasts. The universes come
from the show's ``channels:``; each protocol takes its own range (Art-Net 0..32767, sACN 1..63999), checked before
anything opens. IPv4 only.
"""

from __future__ import annotations

import math
import socket
import sys
from dataclasses import dataclass

from kinematics import ConfigError

from controller.show_channels import ARTNET_UNIVERSES, SACN_UNIVERSES

DMX_FORMS = "artnet[:HOST[:PORT]] or sacn[:HOST[:PORT]]"
ARTNET_BROADCAST = "255.255.255.255"
PROTOCOLS = {"artnet": ("Art-Net", ARTNET_UNIVERSES), "sacn": ("sACN", SACN_UNIVERSES)}


def add_dmx_arguments(parser) -> None:
    from controller.dmx.output import DEFAULT_RATE_HZ

    parser.add_argument("--dmx", metavar="artnet[:HOST[:PORT]]|sacn[:HOST[:PORT]]",
                        help="send the show's `channels:` over Art-Net (UDP 6454; no HOST: broadcast) or sACN / "
                             "E1.31 (UDP 5568; no HOST: multicast 239.255.x.y per universe); each channel's "
                             "on_stop value (default 0) is sent when the play ends, is stopped or faults")
    parser.add_argument("--dmx-rate", type=float, default=DEFAULT_RATE_HZ, metavar="HZ",
                        help=f"DMX frames a second (default {DEFAULT_RATE_HZ:g}, DMX512's refresh ceiling); at "
                             "most one a control tick, so the rig's control rate or more sends every tick")


@dataclass(frozen=True)
class DmxTarget:
    protocol: str        # "artnet" | "sacn"
    host: str | None     # None: Art-Net broadcast / sACN multicast
    port: int


def parse_dmx(text: str) -> DmxTarget:
    """``--dmx``'s value as a target; ConfigError naming the form for anything else."""
    from controller.dmx.artnet import ARTNET_PORT
    from controller.dmx.e131 import SACN_PORT

    protocol, _, rest = text.partition(":")
    if protocol not in PROTOCOLS:
        raise ConfigError([f"--dmx: {text!r}: give {DMX_FORMS}"])
    host, _, port_text = rest.partition(":")
    if protocol == "sacn" and host.isdigit() and not port_text:
        raise ConfigError([f"--dmx: {text!r}: the universes come from the show's `channels:` (each channel's "
                           f"`universe:`); give sacn (multicast) or sacn:HOST[:PORT] (unicast)"])
    port = ARTNET_PORT if protocol == "artnet" else SACN_PORT
    if port_text:
        if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
            raise ConfigError([f"--dmx: {text!r}: the port {port_text!r} must be a number in 1..65535"])
        port = int(port_text)
    return DmxTarget(protocol, host or None, port)


def universe_problems(show, protocol: str) -> list[str]:
    """One line per channel whose universe `protocol` cannot carry."""
    name, (lo, hi) = PROTOCOLS[protocol]
    return [f"{c.where}.universe: {c.universe} is not a {name} universe ({name} takes {lo}..{hi}); renumber "
            f"the show's universes, or send it over {'sACN' if protocol == 'artnet' else 'Art-Net'}"
            for c in show.channels.channels if not lo <= c.universe <= hi]


def _resolve(host: str, port: int, text: str) -> str:
    try:
        return socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)[0][4][0]
    except (socket.gaierror, UnicodeError) as exc:
        raise ConfigError([f"--dmx: {text!r}: cannot resolve host {host!r} ({exc}); give the node's IPv4 "
                           "address"]) from None


def open_dmx(args, show):
    """The DMX output of this play (None without --dmx), its target checked and its socket open; ConfigError
    (exit 2, nothing moved) for a bad --dmx, --dmx-rate, or universe the protocol cannot carry."""
    if args.dmx is None:
        if show.channels is not None:
            print(f"{show.name}: its {len(show.channels.channels)} DMX channels are not sent (add --dmx "
                  f"{DMX_FORMS})", file=sys.stderr)
        return None
    if show.channels is None:
        raise ConfigError([f"--dmx: {show.path.name} has no `channels:`, so there is nothing to send; see the "
                           "show format's `channels:` block"])
    if args.fast:
        raise ConfigError(["--dmx: lights follow the show in real time; not with --fast"])
    if not (math.isfinite(args.dmx_rate) and args.dmx_rate > 0):
        raise ConfigError([f"--dmx-rate: {args.dmx_rate:g} must be a positive number of frames a second"])
    target = parse_dmx(args.dmx)
    problems = universe_problems(show, target.protocol)
    if problems:
        raise ConfigError(problems)
    from controller.dmx.output import DmxOutput

    if target.protocol == "artnet":
        from controller.dmx.artnet import ArtNetSender

        sender = ArtNetSender(_resolve(target.host or ARTNET_BROADCAST, target.port, args.dmx), target.port)
    else:
        from controller.dmx.e131 import SacnSender

        host = None if target.host is None else _resolve(target.host, target.port, args.dmx)
        sender = SacnSender(host, target.port, source_name=f"puppetrig {show.name}")
    return DmxOutput(show, sender, rate_hz=args.dmx_rate, start_s=args.start, loops=args.loops,
                     speed=args.speed)


def chain_ticks(*hooks):
    """One `on_tick(report, show_t)` calling each hook given (None ones left out) in order; None for none."""
    hooks = [h for h in hooks if h is not None]
    if len(hooks) <= 1:
        return hooks[0] if hooks else None

    def on_tick(report, show_t: float) -> None:
        for hook in hooks:
            hook(report, show_t)
    return on_tick


def report_dmx(show, dmx) -> None:
    """After the play: what went out, and a refused send's error."""
    if dmx is None:
        return
    if dmx.error:
        print(f"{show.name}: DMX: {dmx.failed_sends} sends refused, first: {dmx.error}", file=sys.stderr)
    print(f"{show.name}: DMX: {dmx.frames_sent} frames to {dmx.sender.target}, universes "
          f"{', '.join(map(str, show.channels.universes))}; channels left at their on_stop values")


def channel_table(show):
    """The table `check` prints for a show's DMX channels: place, range, keys, the values the track spans."""
    from rich.table import Table

    channels = show.channels
    table = Table(title=f"DMX channels: {len(channels.channels)} in universe(s) "
                        f"{', '.join(map(str, channels.universes))}", title_justify="left")
    for col in ("channel", "universe", "slots", "range", "keys", "min..max", "on_stop"):
        table.add_column(col, justify="left" if col in ("channel", "range") else "right")
    for ch, track in zip(channels.channels, channels.tracks):
        last = ch.address + ch.width - 1
        span = "-" if track is None else f"{track.values.min():g} .. {track.values.max():g}"
        table.add_row(ch.name, str(ch.universe), f"{ch.address}" if last == ch.address else f"{ch.address}-{last}",
                      "0..1" if ch.unit else f"0..{ch.full_scale}", "0" if track is None else str(len(track.times)),
                      span, f"{ch.on_stop:g}")
    return table


def protocol_notes(show) -> list[str]:
    """A line for each channel whose universe one of the protocols cannot carry (`check` tells; `play` refuses)."""
    notes = []
    for protocol, (name, (lo, hi)) in PROTOCOLS.items():
        other = "sACN" if protocol == "artnet" else "Art-Net"
        notes += [f"{c.where}.universe: {c.universe} plays on {other} only ({name} takes {lo}..{hi}, so "
                  f"`play --dmx {protocol}` refuses this show)"
                  for c in show.channels.channels if not lo <= c.universe <= hi]
    return notes
