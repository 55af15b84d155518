"""`puppetrig import MODEL --map MAP --out DIR`: a skinned, animated glTF model (Blender) -> rig, shell, weights, shows.

The conversion is `controller.gltf.importer.import_gltf`; this module only parses and reports.
"""

from __future__ import annotations

import sys


def add_import_parser(sub) -> None:
    from controller.gltf.clips import TOLERANCE_DEG
    from controller.gltf.frames import UP_AXES

    imp = sub.add_parser(
        "import", help="import a skinned glTF model (.glb / .gltf) as a rig, shell mesh, weights and shows",
        description="Read a glTF 2.0 model skinned to one armature (several meshes bound to it, such as body, eyes "
                    "and clothes, become one shell): every skin joint becomes a bone "
                    "(frame = the joint's rest frame with its axes relabelled so that the tangent runs along the "
                    "bone, toward its child: +y for Blender's bones), the joints named in --map get a hinge and a "
                    "servo, the others are fixed. Writes DIR/NAME.yaml (the rig), DIR/NAME.ply (the shell in the "
                    "rest pose), DIR/NAME.weights.npz (its skin weights) and DIR/NAME.CLIP.show.yaml per animation "
                    "clip. "
                    "A mapped joint's angle is its rotation's twist about the mapped axis; what the hinge cannot "
                    "do (the swing) is reported per clip and joint. Shows keep the clip's own keys where they "
                    "are exact (STEP, or LINEAR about the axis alone) and not twice the keys a fit needs, else linear or cubic "
                    "keys (the fewer) within --tolerance-deg; times rounded to 0.1 ms, degrees to 0.01. "
                    "A range_deg in the map is kept and the shows clamped to it (with a warning); without one "
                    "the import proposes a range from the clips, within the servo's travel. glTF is +Y up; "
                    "rigs, the simulation and previews are +Z up, so the model is turned +90 deg about x, "
                    "(x, y, z) -> (x, -z, y), at its root (see --up); joint axes and angles do not change.")
    imp.add_argument("model", help="the .glb, or .gltf with its .bin beside it")
    imp.add_argument("--map", dest="mapping", metavar="MAP",
                     help="servo mapping YAML: joints: {<glTF joint>: {name, axis, range_deg (optional), "
                          "max_speed_dps, max_accel_dps2, servo: {id, model}}} (default: no joints, every bone "
                          "fixed). axis: x, y, z, -x, -y or -z, the glTF joint's own local axes (Blender's "
                          "bone-local X, Y, Z; Blender's +Y runs along the bone); or tangent, normal, binormal "
                          "(or -tangent, -normal, -binormal), "
                          "the imported bone's frame (tangent along the bone, so a tangent hinge is a twist; "
                          "normal the local axis after it, x -> y -> z -> x; binormal = tangent x normal; the "
                          "rig file's header lists them per bone); or [x, y, z] in the glTF joint's local "
                          "frame. The rig file gets the same axis in its bone frame")
    imp.add_argument("--out", required=True, metavar="DIR",
                     help="folder to write the rig, mesh, weights and shows into")
    imp.add_argument("--name", help="rig and file name (default: the mapping's `name`, else the armature's: "
                                    "the root joint's parent node, the skin's skeleton or the root joint; else "
                                    "the model's stem)")
    imp.add_argument("--tolerance-deg", type=float, default=TOLERANCE_DEG, metavar="DEG",
                     help="a sampled show stays within DEG of the clip's angle at every control tick "
                          f"(default {TOLERANCE_DEG:g})")
    imp.add_argument("--up", choices=UP_AXES, default="y",
                     help="the file's up axis. y (default, the glTF standard, as Blender exports): turn the "
                          "model +90 deg about x, (x, y, z) -> (x, -z, y), so glTF's +Y up becomes the rig's +Z up "
                          "and glTF's front (+Z) the rig's -Y. z: the file is +Z up already (exported Z-up, as some "
                          "tools do): keep its coordinates. Only world positions and directions turn; a mapped "
                          "axis (in the joint's local frame) and the shows' angles are the same either way")
    imp.set_defaults(func=cmd_import)


def cmd_import(args) -> int:
    from controller.cli.outputs import check_output_folder
    from controller.gltf.frames import describe_tangents, describe_up
    from controller.gltf.importer import import_gltf

    check_output_folder("--out", args.out)  # made by the import, once nothing can fail before the files
    result = import_gltf(args.model, args.mapping, args.out, name=args.name, tolerance_deg=args.tolerance_deg,
                         up=args.up)
    for line in result.warnings:
        print(f"import: warning: {line}", file=sys.stderr)
    if result.renormalized:
        print(f"import: warning: {result.renormalized} vertices had skin weights not summing to 1; "
              "normalized", file=sys.stderr)
    print(f"import: wrote {result.rig_path} ({len(result.bone_names)} bones), {result.mesh_path} "
          f"({result.n_vertices} vertices), {result.weights_path}")
    print(f"import: coordinates: {describe_up(result.up)}")
    if result.tangents:
        print(f"import: bone frames: tangent along each bone, {describe_tangents(result.tangents)} "
              f"(per bone in {result.rig_path.name}'s header)")
    for joint, (lo, hi) in result.proposed_ranges.items():
        print(f"import: {joint}: range_deg proposed {lo:g}..{hi:g} from the clips; narrow it to what the "
              "mechanism allows")
    rate = _control_rate(result.rig_path)
    for report in result.joints:
        print(f"import: clip {report.clip!r}: {report.joint}: {report.describe(rate, args.tolerance_deg)}")
    for show in result.show_paths:
        print(f"import: wrote {show}")
    print(f"import: check it with `puppetrig check {result.rig_path}`"
          + (f", play it with `puppetrig play {result.show_paths[0]} --backend dry`" if result.show_paths else ""))
    return 0


def _control_rate(rig_path) -> float:
    from kinematics import load_rig

    return load_rig(rig_path).control_rate_hz
