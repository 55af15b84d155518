"""puppetrig sim: the MuJoCo model of a rig.

Commands:
  sim export RIG OUT.xml   write the rig's MuJoCo model as MJCF XML

The file is written atomically (a temporary file beside it, then renamed), so a reader never sees
half a model. Exit status: 0 fine, 2 a bad rig file or output path.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from kinematics import load_rig
from kinematics.files import write_atomic

EXIT_OK, EXIT_BAD_INPUT = 0, 2


def cmd_sim_export(args) -> int:
    from controller.cli.outputs import check_output

    out = check_output("OUT", args.out, inputs=[args.rig], example=Path(args.rig).stem + ".xml")
    from sim.model import to_mjcf
    from skin_preview.shell import shell_for

    rig = load_rig(args.rig)
    shell = shell_for(rig) if rig.shell is not None else None  # MuJoCo's viewer shows it as a skin
    write_atomic(out, to_mjcf(rig, shell))
    return EXIT_OK


def add_sim_parser(subparsers) -> None:
    """Add ``sim`` (with ``sim export``) to the main CLI's subparsers."""
    sim = subparsers.add_parser("sim", help="the MuJoCo model of a rig",
                                description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    sim_sub = sim.add_subparsers(dest="sim_command", metavar="COMMAND", required=True)
    export = sim_sub.add_parser("export", help="write the rig's MuJoCo model as MJCF XML",
                                description="Build the rig's MuJoCo model (one body per bone, one hinge per "
                                            "joint, one position actuator per servo) and write it as MJCF XML.")
    export.add_argument("rig", help="a rig YAML file")
    export.add_argument("out", help="the MJCF file to write, e.g. arm3.xml (its folder must exist)")
    export.set_defaults(func=cmd_sim_export)


if __name__ == "__main__":  # python -m controller.cli.sim_export sim export RIG OUT.xml
    from controller.cli import main

    sys.exit(main())
