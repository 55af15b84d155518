"""MIDI ports (mido with python-rtmidi) for MTC: an input feeding a `Chaser`, an output for an `MtcMaster`.

A port is named as mido lists it (``mido.get_input_names()``), or by a part of that name; ``virtual:NAME`` opens
a virtual port called NAME instead (ALSA sequencer, CoreMIDI), for another program on this machine to connect
to. rtmidi stamps nothing we use: each message is stamped with the player's clock as mido's callback sees it.
"""

from __future__ import annotations

import logging

from controller.timecode.chase import Chaser
from controller.timecode.mtc import QuarterFrameAssembler

log = logging.getLogger(__name__)

VIRTUAL = "virtual:"


class MidiPortError(OSError):
    """No MIDI port of that name, or no MIDI system (no ALSA sequencer): the message says which and what there is."""


def _open(kind: str, name: str | None, **kwargs):
    import mido

    opener, lister = (mido.open_input, mido.get_input_names) if kind == "input" else \
        (mido.open_output, mido.get_output_names)
    try:
        if name is not None and name.startswith(VIRTUAL):
            return opener(name[len(VIRTUAL):] or "puppetrig", virtual=True, **kwargs)
        names = lister()
        if name is None:
            if not names:
                raise MidiPortError(f"no MIDI {kind} ports; name one, or `{VIRTUAL}NAME` for a virtual port")
            return opener(names[0], **kwargs)
        matches = [n for n in names if n == name] or [n for n in names if name.lower() in n.lower()]
        if not matches:
            raise MidiPortError(f"no MIDI {kind} port {name!r}; there are: {', '.join(names) or 'none'}")
        return opener(matches[0], **kwargs)
    except MidiPortError:
        raise
    except (OSError, RuntimeError, SystemError) as exc:  # rtmidi: no ALSA sequencer, a port gone
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        hint = " (no ALSA sequencer: /dev/snd/seq, the snd-seq module)" if "ALSA sequencer" in first else ""
        raise MidiPortError(f"MIDI {kind} {name or '(default)'}: {first}{hint}") from exc


class MtcChase:
    """A MIDI input whose MTC feeds a `Chaser` (a context manager: the port is open inside it)."""

    def __init__(self, chaser: Chaser, clock, port: str | None = None):
        self.chaser, self.clock, self.port_name = chaser, clock, port
        self.decoder = QuarterFrameAssembler()
        self._port = None

    def feed(self, clock_t: float, data: bytes) -> None:
        """One MIDI message's bytes heard at `clock_t` (the callback's work; tests call it directly)."""
        heard = self.decoder.feed(clock_t, data)
        if heard is not None:
            self.chaser.heard(heard.clock_t, heard.t_s, forward=heard.forward)

    def _callback(self, message) -> None:
        self.feed(self.clock.now(), bytes(message.bytes()))

    def __enter__(self):
        self._port = _open("input", self.port_name, callback=self._callback)
        return self

    @property
    def name(self) -> str:
        return self._port.name if self._port is not None else str(self.port_name)

    def __exit__(self, *exc):
        if self._port is not None:
            self._port.close()
        return False


class MidiSender:
    """``send(bytes)`` to a MIDI output (an `MtcMaster`'s output); a context manager."""

    def __init__(self, port: str | None):
        self.port_name = port
        self._port = None

    def __enter__(self):
        self._port = _open("output", self.port_name)
        return self

    @property
    def name(self) -> str:
        return self._port.name if self._port is not None else str(self.port_name)

    def __call__(self, data: bytes) -> None:
        import mido

        self._port.send(mido.Message.from_bytes(list(data)))

    def __exit__(self, *exc):
        if self._port is not None:
            self._port.close()
        return False
