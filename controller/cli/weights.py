"""`puppetrig weights RIG`: compute the shell's skin weights and write them where `weights: from-file` reads them.

``--method nearest | blend`` are :mod:`skin_preview.weights`' distance weights, ``parts`` a sculpted shell's own
(:mod:`skin_preview.shell`); ``--method heat`` is bone heat
(:mod:`skin_preview.heat`, Baran & Popovic 2007: heat diffused from the bones over the shell surface, what
Blender's "With Automatic Weights" does). The output path is checked before the rig is read; the file is
written whole or not at all.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

METHODS = ("nearest", "blend", "parts", "heat")


def add_weights_parser(sub) -> None:
    weights = sub.add_parser(
        "weights", help="compute a rig's skin weights and save them (.npz)",
        description="Compute skin weights of the rig's shell from its rest pose and save them, keyed by bone "
                    "name. By default they go where `shell: {weights: from-file}` reads them: "
                    "<mesh stem>.weights.npz beside the shell mesh, or <rig stem>.weights.npz beside the rig "
                    "file for a generated tube.")
    weights.add_argument("rig", help="the rig YAML file")
    weights.add_argument("--method", choices=METHODS, default=None,
                         help="nearest: each vertex on its nearest bone; blend: smooth over the 4 nearest; parts: "
                              "a sculpt's own (each part's share); heat: "
                              "bone heat, diffused over the shell from the bones each vertex sees (default: the "
                              "rig's shell.weights, or blend)")
    weights.add_argument("--out", metavar="FILE.npz", help="where to write (default: where from-file reads)")
    weights.set_defaults(func=cmd_weights)


def compute_weights(rig, method: str):
    """(shell, bone_indices, bone_weights) of the rig's shell by `method` (one of METHODS)."""
    from skin_preview.shell import INFLUENCES, shell_for

    if method != "heat":
        shell = shell_for(rig, method)
        return shell, shell.bone_indices, shell.bone_weights
    from skin_preview.heat import heat_weights

    shell = shell_for(rig, "nearest")  # the mesh; its weights are replaced
    idx, w = heat_weights(shell.vertices, shell.faces, rig, k=INFLUENCES)
    return shell, idx, w


def cmd_weights(args) -> int:
    import numpy as np
    from rich.console import Console
    from rich.table import Table

    from controller.cli.outputs import check_output
    from kinematics import load_rig
    from skin_preview.shell import weights_path
    from skin_preview.weights import save_weights

    if args.out:  # before the rig is read: a bad path is told at once
        check_output("--out", args.out, suffixes=(".npz",), inputs=[args.rig])
    rig = load_rig(args.rig)
    method = args.method
    if method is None:
        method = rig.shell.weights if rig.shell is not None and rig.shell.weights in METHODS else "blend"
    out = Path(args.out) if args.out else weights_path(rig)
    check_output("--out", out, suffixes=(".npz",))
    started = time.perf_counter()
    _, idx, w = compute_weights(rig, method)
    seconds = time.perf_counter() - started
    save_weights(out, idx, w, rig.bone_names)

    V, K = idx.shape
    heaviest = idx[np.arange(V), np.argmax(w, axis=1)] if V else np.zeros(0, dtype=int)
    per_bone = np.bincount(idx.ravel(), weights=w.ravel(), minlength=rig.n_bones)
    table = Table(title=f"{rig.name}: {method} weights of {V} shell vertices, {K} influences each",
                  title_justify="left")
    for col in ("index", "bone", "vertices (heaviest)", "weight share"):
        table.add_column(col, justify="left" if col == "bone" else "right")
    counts = np.bincount(heaviest, minlength=rig.n_bones)
    for b, name in enumerate(rig.bone_names):
        table.add_row(str(b), name, str(int(counts[b])), f"{100 * per_bone[b] / max(V, 1):.1f} %")
    Console(width=None if sys.stdout.isatty() else 140, highlight=False).print(table)
    print(f"wrote {out}: {V} vertices x {K} influences over {rig.n_bones} bones ({method} weights, "
          f"{seconds:.2f} s)")
    return 0
