"""Timecode: chase a show-control master (MIDI Timecode, OSC time, QLab-style cues), or be one.

- `mtc`: MTC frame labels (24, 25, 29.97 drop-frame, 30 fps) and messages, the quarter-frame assembler (pure);
- `chase`: the `Chaser`: timestamped times in, the show time to play out (lock, freewheel, jumps, offset; pure);
- `master`: `MtcMaster` / `OscMaster`: the show's ticks out as MTC or OSC time (pure, given a `send`);
- `osc`, `midi`: the ports (python-osc over UDP; mido with python-rtmidi), each a thin shell around the above.

The player (`controller.player.Player`, ``show_time=``) asks a `Chaser` for each tick's show time; the masters hang
on its ``on_tick``. `controller.cli.timecode_options` wires them to ``puppetrig play``.
"""
