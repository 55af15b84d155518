"""Standalone shows: a show baked into a microcontroller player that needs no computer (issue 14).

`bake(show)` runs the show offline through the command stream (`offline`), fits each joint's limited goal
stream in ticks as fixed-point Hermite segments and exact runs (`codec`) that the integer limiter the C core
runs (`fixed`), held to the rig's limits, passes unchanged (`fit`); `write_sources` writes the portable C player
(templates in ``c/``) for a POSIX host, OpenCR or an ESP32. `puppetrig bake` (controller/cli/bake.py) is the
command.
"""

from controller.bake.generate import (
    TARGETS,
    Baked,
    bake,
    build_command,
    check_fits,
    write_sources,
)

__all__ = ["TARGETS", "Baked", "bake", "build_command", "check_fits", "write_sources"]
