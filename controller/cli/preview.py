"""`puppetrig preview SHOW`: pictures and exports of the skinned shell (`weights RIG`: controller/cli/weights.py).

The output's suffix picks what `preview` writes:
  .png   one frame (at --at T, default the middle of the show), or a contact sheet: --sheet N frames
         evenly spaced from the show's start to its end, --sheet-times 3.0,3.1,3.2 at those moments,
         or --sheet-range 9.8:11.2:8 (START:END:COUNT, evenly, both ends included)
  .gif   the whole show at --fps
  .mp4   the whole show at --fps, H.264, with the show's `audio:` muxed in (AAC, from the first frame)
         Every frame of a .png, .gif, .mp4 and of a sheet carries its show time ("t = 3.10 s", bottom
         left). --curves adds under each .png / .gif / .mp4 frame a strip of the moving joints' curves
         (degrees against show time, on one axis) with a playhead at the frame's time.
         One camera for the whole run: --camera three-quarter (front right, slightly above; or front,
         side, top) framing at ~70 % of the height a still's own pose, a sheet's, GIF's or MP4's whole
         show (--frame pose|show picks; --focus head frames that bone's skin); --fov DEG, --distance M.
         A studio: key, fill and rim light, the key's soft shadow on the floor (--no-shadows: none), a
         grey gradient backdrop.
         --compare lbs without --at renders the moment the two methods differ most (and says when).
  .npz   no rendering: vertices (F, V, 3) float32, the deformed shell; times (F,) s; faces (n, 3)
         int32; angles (F, J) rad; joint_names; method (and with --compare: compare_vertices,
         compare_method); the whole show at --fps, or one frame with --at
  .glb   no rendering: the show as a skinned, animated glTF 2.0 for Blender or any glTF viewer: the
  .gltf  bones as joints, the shell with its four heaviest weights, one rotation channel per joint
         sampled at --fps (default: the rig's control rate), thinned with --tolerance-deg; .gltf
         writes its .bin beside it. glTF viewers skin with linear blending, whatever --method says
Animations and the report take frames at t = k / fps for k = 0 .. floor(duration * fps).
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

from controller.cli.preview_frames import frame_times

METHODS = ("dqs", "lbs", "nearest")  # skin_preview.skinning.METHODS, without importing it here
WEIGHT_METHODS = ("nearest", "blend", "from-file", "parts", "heat")  # skin_preview.shell.WEIGHT_METHODS
SUFFIXES = (".png", ".gif", ".mp4", ".npz", ".glb", ".gltf")
GLTF_SUFFIXES = (".glb", ".gltf")
DEFAULT_FPS = 20.0
DEFAULT_SIZE = "640x480"
CAMERAS = ("three-quarter", "front", "side", "top")  # skin_preview.camera.CAMERA_PRESETS, default first
RENDER_FLAGS = (("--camera", "camera", CAMERAS[0]), ("--fov", "fov", None), ("--distance", "distance", None),
                ("--no-shadows", "no_shadows", False), ("--report-on-image", "report_on_image", False),
                ("--frame", "frame", None), ("--focus", "focus", None),
                ("--strain", "strain", False), ("--max-stretch", "max_stretch", None))
#: Frames a show may be cut into: 10 minutes at 60 fps. More is a typo in --fps.
MAX_FRAMES = 36000


def add_preview_parser(sub) -> None:
    preview = sub.add_parser(
        "preview", help="render or export the puppet's skinned shell over a show",
        description="Deform the rig's shell (its `shell:` block, or a tube) over a show with nearest-bone,\n"
                    "linear-blend or dual-quaternion skinning, and render it offscreen with MuJoCo, or export\n"
                    "the deformed vertices.",
        epilog=__doc__.split("\n\n", 1)[1], formatter_class=_raw_formatter())
    preview.add_argument("show", help="the show YAML file")
    preview.add_argument("--rig", help="use this rig instead of the show's `rig:`")
    preview.add_argument("--method", choices=METHODS, default="dqs", help="skinning method (default: dqs)")
    preview.add_argument("--compare", choices=METHODS, metavar="METHOD",
                         help="render a second method beside the first, each half labelled (e.g. --compare lbs)")
    preview.add_argument("--weights", choices=WEIGHT_METHODS,
                         help="skin weights instead of the rig's `shell.weights` (from-file: see `weights`)")
    preview.add_argument("--at", type=float, metavar="T", help="show time of a .png or .npz frame, s "
                                                                 "(default: the middle of the show; with --compare, "
                                                                 "where the two methods differ most)")
    preview.add_argument("--sheet", type=int, metavar="N", help="with a .png: a contact sheet of N frames")
    preview.add_argument("--sheet-times", metavar="T,T,...",
                         help="with a .png: a contact sheet at these show times, s (e.g. 3.0,3.1,3.2)")
    preview.add_argument("--sheet-range", metavar="START:END:COUNT",
                         help="with a .png: a contact sheet of COUNT frames evenly from START to END s, both "
                              "included (e.g. 9.8:11.2:8)")
    preview.add_argument("--curves", action="store_true",
                         help="under each .png / .gif / .mp4 frame: the moving joints' curves (deg against show "
                              "time) with a playhead at the frame's time")
    preview.add_argument("--fps", type=float, default=None,
                         help=f"frames per second of .gif, .mp4, .npz and --report (default {DEFAULT_FPS:g}); "
                              "samples per second of .glb / .gltf (default: the rig's control rate)")
    preview.add_argument("--tolerance-deg", type=float, metavar="DEG",
                         help="with .glb / .gltf: thin each joint's keys to within DEG of the samples "
                              "(default: keep every sample)")
    preview.add_argument("--size", default=DEFAULT_SIZE, metavar="WxH",
                         help=f"pixels of one panel (default {DEFAULT_SIZE}; --compare doubles the width)")
    preview.add_argument("--skeleton", action="store_true", help="draw the bones inside a translucent shell")
    preview.add_argument("--camera", choices=CAMERAS, default=CAMERAS[0],
                         help="the view, framing the whole show (default three-quarter: front right, slightly above)")
    preview.add_argument("--fov", type=float, metavar="DEG", help="vertical field of view (default 35)")
    preview.add_argument("--distance", type=float, metavar="M",
                         help="camera distance from the show's centre, m (default: the puppet fills ~70 %% of the "
                              "height)")
    preview.add_argument("--frame", choices=("pose", "show"),
                         help="what the camera frames: pose (the pictures' own poses; default for one picture) or "
                              "show (the whole show; default for sheets, .gif, .mp4)")
    preview.add_argument("--focus", metavar="BONE[,BONE]",
                         help="frame only the skin of these bones and their descendants (e.g. --focus head)")
    preview.add_argument("--no-shadows", action="store_true", help="no shadow on the floor (frames ~10-25 %% faster)")
    preview.add_argument("--strain", action="store_true",
                         help="colour the shell by its largest stretch (red) and compression (blue) relative to rest, "
                              "per triangle, saturated at the rig's shell.max_stretch (or --max-stretch)")
    preview.add_argument("--max-stretch", type=float, metavar="RATIO",
                         help="with --strain: the stretch ratio painted full red (1 / RATIO full blue); default: the "
                              "rig's shell.max_stretch, 1.3 unless set")
    preview.add_argument("--report", action="store_true",
                         help="print per joint the shell's volume change, collapse and bulge under --method and "
                              "LBS (or --compare) over the show")
    preview.add_argument("--report-on-image", action="store_true",
                         help="--report, and its figures for the whole show drawn onto each picture (top right)")
    preview.add_argument("--quiet", action="store_true", help="no progress bar")
    preview.add_argument("--out", required=True, metavar="FILE", help="output: .png, .gif, .mp4, .npz, .glb or .gltf")
    preview.set_defaults(func=cmd_preview)


def _raw_formatter():
    import argparse

    return argparse.RawDescriptionHelpFormatter


# --------------------------------------------------------------------------- checks


def _check_out(out: Path, allowed=SUFFIXES, inputs=()) -> str:
    """The output's suffix, once `controller.cli.outputs.check_output` has found the path writable."""
    from controller.cli.outputs import check_output

    check_output("--out", out, suffixes=allowed, inputs=inputs)
    return out.suffix.lower()


def _parse_size(text: str) -> tuple[int, int]:
    from kinematics import ConfigError

    m = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not m:
        raise ConfigError([f"--size: {text!r} is not WxH in pixels, e.g. {DEFAULT_SIZE}"])
    w, h = int(m.group(1)), int(m.group(2))
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ConfigError([f"--size: {w}x{h}: each side must be 16 .. 8192 pixels"])
    return w, h


def _times(args, show, suffix: str):
    """Frame times of this run, after checking --at, the sheet options, --curves and --fps against the output."""
    import numpy as np

    from kinematics import ConfigError

    if not (math.isfinite(args.fps) and args.fps > 0):
        raise ConfigError([f"--fps: {args.fps:g} must be a positive number"])
    sheet = _sheet_times(args, show, suffix)
    if args.curves and suffix not in (".png", ".gif", ".mp4"):
        raise ConfigError([f"--curves: a strip under the pictures of a .png, .gif or .mp4, not of a {suffix}"])
    if args.curves and sheet is not None:
        raise ConfigError([f"--curves: a strip under one picture (a .png frame, .gif or .mp4), not under a "
                           f"contact sheet; drop --curves or {_sheet_flag(args)}"])
    if sheet is not None:
        return sheet
    if args.at is not None:
        if suffix not in (".png", ".npz"):
            raise ConfigError([f"--at: picks one frame of a .png or .npz; a {suffix} covers the whole show"])
        return np.array([_in_show("--at", args.at, show)])
    if suffix == ".png":
        return np.array([0.5 * show.duration])
    times = frame_times(show.duration, args.fps)
    if len(times) > MAX_FRAMES:
        raise ConfigError([f"--fps: {args.fps:g} gives {len(times)} frames over {show.duration:g} s; "
                           f"the most is {MAX_FRAMES}"])
    return times


SHEET_FLAGS = (("--sheet", "sheet"), ("--sheet-times", "sheet_times"), ("--sheet-range", "sheet_range"))


def _sheet_flag(args) -> str | None:
    given = [flag for flag, attr in SHEET_FLAGS if getattr(args, attr, None) is not None]
    return given[0] if given else None


def _sheet_times(args, show, suffix: str):
    """The show times of a contact sheet's tiles, in order, or None when no sheet option is given."""
    import numpy as np

    from kinematics import ConfigError

    given = [flag for flag, attr in SHEET_FLAGS if getattr(args, attr, None) is not None]
    if not given:
        return None
    flag = given[0]
    if len(given) > 1:
        raise ConfigError([f"{given[1]}: not with {flag}: a contact sheet takes one of --sheet N, "
                           f"--sheet-times T,T,... or --sheet-range START:END:COUNT"])
    if suffix != ".png":
        raise ConfigError([f"{flag}: a contact sheet is a .png, not {suffix}"])
    if args.at is not None:
        raise ConfigError([f"--at: picks one frame; a contact sheet has its own times; give --at or {flag}, "
                           f"not both"])
    if flag == "--sheet":
        if args.sheet < 1:
            raise ConfigError([f"--sheet: {args.sheet} must be 1 or more frames"])
        return np.linspace(0.0, show.duration, args.sheet) if args.sheet > 1 else np.array([0.5 * show.duration])
    if flag == "--sheet-times":
        return np.array([_in_show(flag, t, show) for t in _numbers(flag, args.sheet_times.split(","),
                                                                   "show times in s separated by commas, "
                                                                   "e.g. 3.0,3.1,3.2")])
    return _sheet_range(args.sheet_range, show)


def _numbers(flag: str, items, allowed: str) -> list[float]:
    from kinematics import ConfigError

    values = []
    for item in items:
        try:
            value = float(item)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise ConfigError([f"{flag}: {item.strip()!r} is not a number; give {allowed}"])
        values.append(value)
    return values


def _sheet_range(text: str, show):
    """``START:END:COUNT`` as COUNT times from START to END s, both included."""
    import numpy as np

    from kinematics import ConfigError

    allowed = "START:END:COUNT (show times in s, START before END, COUNT a whole number >= 2), e.g. 9.8:11.2:8"
    parts = text.split(":")
    if len(parts) != 3:
        raise ConfigError([f"--sheet-range: {text!r} is not {allowed}"])
    start, end = (_in_show("--sheet-range", t, show) for t in _numbers("--sheet-range", parts[:2], allowed))
    if not re.fullmatch(r"\s*\d+\s*", parts[2]) or int(parts[2]) < 2:
        raise ConfigError([f"--sheet-range: COUNT {parts[2].strip()!r} is not a whole number >= 2; give {allowed}"])
    if not start < end:
        raise ConfigError([f"--sheet-range: START {start:g} s is not before END {end:g} s; give {allowed}"])
    return np.linspace(start, end, int(parts[2]))


def _in_show(flag: str, t: float, show) -> float:
    """``t`` clamped onto the show's 0 .. duration, once it is found inside it (to within rounding)."""
    from kinematics import ConfigError

    if not (math.isfinite(t) and -1e-9 <= t <= show.duration + 1e-9):
        raise ConfigError([f"{flag}: {t:g} s is outside the show {show.name!r}, which runs 0 .. "
                           f"{show.duration:g} s"])
    return min(max(t, 0.0), show.duration)


# --------------------------------------------------------------------------- preview


def cmd_preview(args) -> int:
    from kinematics import ConfigError
    from skin_preview.curves import strip_height
    from skin_preview.shell import shell_for

    from controller.cli.shows import load_show_for_cli as load_show

    out = Path(args.out)
    suffix = _check_out(out, inputs=[p for p in (args.show, args.rig) if p])
    _check_render_flags(args, suffix)
    if suffix in GLTF_SUFFIXES:
        return _export_gltf(args, out)
    if args.tolerance_deg is not None:
        raise ConfigError([f"--tolerance-deg: thins the keys of a .glb or .gltf, not of a {suffix}"])
    if args.fps is None:
        args.fps = DEFAULT_FPS
    width, height = _parse_size(args.size)
    if args.compare is not None and args.compare == args.method:
        raise ConfigError([f"--compare: {args.compare} is already the --method; compare with another of "
                           f"{', '.join(m for m in METHODS if m != args.method)}"])
    show = load_show(args.show, rig_path=args.rig)
    times = _times(args, show, suffix)
    sound = _soundtrack(show, suffix, len(times), args.fps)  # a bad sound file stops here, before any rendering
    rig = show.rig
    if args.strain:  # the colours saturate at the rig's own limit, the one `check SHOW --strain` fails past
        from controller.cli.strain import rig_limit

        args.strain_limit = rig_limit(rig, args.max_stretch)
    shell = shell_for(rig, args.weights)
    angles = show.sample(times)
    methods = [args.method] + ([args.compare] if args.compare else [])
    if _compare_moment(args, suffix):
        times = _largest_difference(show, shell, methods, args.fps)
        angles = show.sample(times)

    started = time.perf_counter()
    if suffix == ".npz":
        _write_npz(out, rig, shell, times, angles, methods)
        what = f"{len(times)} frames x {shell.n_vertices} vertices"
    else:
        from controller.cli.preview_frames import render, report

        figures = report(show, shell, args, print_table=False) if args.report_on_image else None
        count = render(args, out, suffix, show, shell, times, angles, methods, width, height, sound, figures,
                       sheet=_sheet_flag(args) is not None)
        elapsed = time.perf_counter() - started
        panel = f"{width * len(methods)}x{height}"
        if args.curves:
            panel += f" + a {strip_height(height)} px curve strip"
        what = (f"{'contact sheet of ' if _sheet_flag(args) else ''}{count} frame{'s' if count != 1 else ''}, "
                f"{panel}, in {elapsed:.1f} s")
    print(f"wrote {out}: {what}, {' | '.join(methods)} skinning of {shell.n_vertices} vertices"
          + (f", with {show.audio.path.name} ({sound[0].shape[1]} ch, {sound[1]} Hz)" if sound else ""))
    if show.audio is not None and sound is None and suffix == ".gif":
        print(f"note: a GIF has no sound; write an .mp4 to hear {show.audio.path.name} with the motion")
    if args.report or args.report_on_image:
        from controller.cli.preview_frames import report

        report(show, shell, args)
    return 0


def _check_render_flags(args, suffix: str) -> None:
    """The camera, shadow and on-image options draw pictures: refused for the exports, checked for range."""
    from kinematics import ConfigError

    if suffix not in (".png", ".gif", ".mp4"):
        for flag, attr, default in RENDER_FLAGS:
            if getattr(args, attr) != default:
                raise ConfigError([f"{flag}: a rendering option, for a .png, .gif or .mp4; a {suffix} holds no "
                                   f"picture"])
    if args.max_stretch is not None and not args.strain:
        raise ConfigError([f"--max-stretch: the saturation of --strain's colours; add --strain (--strain --max-stretch "
                           f"{args.max_stretch:g})"])
    if args.max_stretch is not None and not (math.isfinite(args.max_stretch) and args.max_stretch > 1.0):
        raise ConfigError([f"--max-stretch: expected a stretch ratio > 1 (e.g. 1.3), got {args.max_stretch:g}"])
    if args.fov is not None and not (math.isfinite(args.fov) and 5.0 <= args.fov <= 120.0):
        raise ConfigError([f"--fov: {args.fov:g} must be degrees in 5 .. 120"])
    if args.distance is not None and not (math.isfinite(args.distance) and args.distance > 0.0):
        raise ConfigError([f"--distance: {args.distance:g} must be a positive number of metres"])


def _compare_moment(args, suffix: str) -> bool:
    """A --compare .png without --at or a sheet is rendered where the two methods differ most."""
    return args.compare is not None and suffix == ".png" and args.at is None and _sheet_flag(args) is None


def _largest_difference(show, shell, methods, fps: float):
    """The show time (1,) where ``methods`` part most over the show sampled at ``fps``, printed."""
    import numpy as np

    from skin_preview.compare import largest_difference_time, method_differences

    times = frame_times(show.duration, fps)
    angles = show.sample(times)
    t = largest_difference_time(show.rig, shell, times, angles, methods)
    gap = method_differences(show.rig, shell, show.sample(np.array([t])), methods)[0]
    print(f"{' | '.join(methods)}: rendered at t = {t:.2f} s, where they differ most ({1000 * gap:.1f} mm at the "
          f"worst vertex; --at T picks another moment)")
    return np.array([t])


def _export_gltf(args, out: Path) -> int:
    from kinematics import ConfigError
    from skin_preview.shell import shell_for

    from controller.gltf.export import export_gltf
    from controller.cli.shows import load_show_for_cli as load_show

    for flag, value, why in (("--at", args.at, "a glTF animation spans the whole show"),
                             ("--sheet", args.sheet, "a contact sheet is a .png"),
                             ("--sheet-times", args.sheet_times, "a contact sheet is a .png"),
                             ("--sheet-range", args.sheet_range, "a contact sheet is a .png"),
                             ("--curves", args.curves or None, "the curve strip goes under a .png, .gif or .mp4"),
                             ("--compare", args.compare, "a glTF file holds one skin, which the viewer skins")):
        if value is not None:
            raise ConfigError([f"{flag}: not with {out.suffix}: {why}"])
    if args.fps is not None and not (math.isfinite(args.fps) and args.fps > 0):
        raise ConfigError([f"--fps: {args.fps:g} must be a positive number"])
    if args.tolerance_deg is not None and not (math.isfinite(args.tolerance_deg) and args.tolerance_deg > 0):
        raise ConfigError([f"--tolerance-deg: {args.tolerance_deg:g} must be a positive number of degrees"])
    show = load_show(args.show, rig_path=args.rig)
    fps = args.fps if args.fps is not None else show.rig.control_rate_hz
    if args.fps is not None and show.duration * fps + 1 > MAX_FRAMES:  # a typo in --fps, not a long show
        raise ConfigError([f"--fps: {fps:g} gives {int(show.duration * fps) + 1} samples over {show.duration:g} s; "
                           f"the most is {MAX_FRAMES}"])
    shell = shell_for(show.rig, args.weights)
    result = export_gltf(show, shell, out, fps=fps, tolerance_deg=args.tolerance_deg)
    thinned = f", thinned to within {args.tolerance_deg:g} deg" if args.tolerance_deg is not None else ""
    print(f"wrote {out}: {result.n_bones} bones, {result.n_vertices} shell vertices, animation {show.name!r} "
          f"of {show.duration:g} s: {result.n_keys} rotation keys over {show.rig.n_joints} joints, sampled at "
          f"{fps:g} Hz{thinned} (viewers skin it with linear blending)")
    if args.report:
        from controller.cli.preview_frames import report

        args.fps = fps if args.fps is not None else DEFAULT_FPS
        report(show, shell, args)
    return 0


def _write_npz(out, rig, shell, times, angles, methods) -> None:
    import numpy as np

    from skin_preview.images import write_npz
    from skin_preview.shell import deform

    arrays = dict(vertices=deform(shell, rig, angles, methods[0]).astype(np.float32), times=times,
                  faces=shell.faces.astype(np.int32), angles=angles, joint_names=np.array(rig.joint_names, dtype=str),
                  method=np.array(methods[0]))
    if len(methods) > 1:
        arrays.update(compare_vertices=deform(shell, rig, angles, methods[1]).astype(np.float32),
                      compare_method=np.array(methods[1]))
    write_npz(out, **arrays)


def _soundtrack(show, suffix: str, n_frames: int, fps: float):
    """The show's sound placed on the MP4's timeline, ``(samples (N, C) float32, rate)``, or None (no `audio:`,
    or not an MP4). The video lasts ``n_frames / fps`` s from show time 0; the sound is cut or padded with
    silence to exactly that, through the player's own placement (`Soundtrack.render`: offset, gain, trim)."""
    if show.audio is None or suffix != ".mp4":
        return None
    from controller.audio.soundtrack import load_soundtrack

    track = load_soundtrack(show)
    track.start_at(0.0, 0.0)  # device frame 0 plays show time 0, the first video frame
    return track.render(0, round(n_frames / fps * track.rate)), track.rate
