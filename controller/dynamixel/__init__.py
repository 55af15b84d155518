"""Dynamixel X-series servos on a Protocol 2.0 bus.

`tables` (control tables, data only), `protocol` (a pure Protocol 2.0 codec), `servo_map` and
`errors` (the kinds of bus failure) import nothing heavy. ``dynamixel_sdk`` is imported only by the
modules that talk to a port: `port` (the SDK's port and packet handler, tamed), `group_io` (the tick's
Sync Write and (Fast) Sync Read), `bus` (the ``dynamixel`` backend of one bus: open, tick, close; its
rotating slow reads are `slow_reads`) and `scan` (scan and reboot, without a rig). `buses` runs one `bus`
backend per bus of a rig that has several, side by side, as one backend.
"""
