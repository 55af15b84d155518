"""The sound options of the commands that play shows (`play`, `live`): --no-audio, --audio-device,
--list-audio-devices, written once so both say the same."""

from __future__ import annotations

AUDIO_DEVICE_HELP = ("the sound output: a number or (part of) a name from --list-audio-devices, or `null` "
                     "(miniaudio's null device: the sound is discarded, its clock still runs the show); "
                     "default: the system's default output")


def add_audio_arguments(parser, no_audio_help: str) -> None:
    """--no-audio (its help: what the command does without sound), --audio-device, --list-audio-devices."""
    parser.add_argument("--no-audio", action="store_true", help=no_audio_help)
    parser.add_argument("--audio-device", metavar="NAME|INDEX", help=AUDIO_DEVICE_HELP)
    parser.add_argument("--list-audio-devices", action="store_true", help="list the sound outputs and exit")


def list_audio_devices() -> int:
    """Print the sound outputs, numbered as --audio-device takes them; exit status 0."""
    from controller.audio.device import list_devices

    outputs = list_devices()
    if not outputs:
        print("no sound outputs found; `--audio-device null` plays on miniaudio's null device (sound discarded), "
              "--no-audio on the system clock")
    for out in outputs:
        print(f"{out.index}: {out.name} ({out.backend})")
    return 0
