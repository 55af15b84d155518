"""The rendering half of `puppetrig preview`: one camera for the run, the frames, their labels and files.

`controller.cli.preview` reads the options and the show; this module frames the run once
(:func:`camera_points`: a still its own pose, a sheet, GIF or MP4 the whole show sampled at --fps; --frame
picks, --focus narrows to some bones' skin; the floor always sits under the whole show), renders, labels each frame with its time (and, asked, the
--report figures), and writes the PNG, contact sheet, GIF or MP4.
"""

from __future__ import annotations

import math
import sys

#: The --report figures drawn onto the image: the show as written (all joints), per method.
REPORT_COLUMNS = ("", "volume", "min radius", "max bulge")


def frame_times(duration: float, fps: float):
    """Show times (F,) of an animation: k / fps for k = 0 .. floor(duration * fps)."""
    import numpy as np

    n = int(math.floor(duration * fps + 1e-9)) + 1
    return np.arange(n) / fps


def render_options(args, width: int, height: int):
    from skin_preview.render import RenderOptions, View

    view = View(args.camera, fovy_deg=args.fov, distance_m=args.distance)
    return RenderOptions(width=width, height=height, skeleton=args.skeleton, view=view, shadows=not args.no_shadows,
                         strain=getattr(args, "strain_limit", None))


def camera_points(args, show, shell, methods, angles):
    """``(floor, aim)``: the points ``(N, 3)`` the floor and lights sit round (the shell under every method over the
    whole show, so the floor never moves between pictures of one show) and those the camera frames, None for the
    same. ``--frame pose`` (the default for one picture) aims at the run's own poses ``angles (T, J)``, ``show``
    (the default for sheets, GIF and MP4) at the whole show; ``--focus BONE,...`` at the vertices those bones
    (and their descendants) carry."""
    import numpy as np

    from kinematics import ConfigError
    from skin_preview.camera import focus_vertices, framing_points

    show_angles = show.sample(frame_times(show.duration, args.fps))
    floor = np.concatenate([framing_points(show.rig, shell, show_angles, m) for m in methods])
    focus = getattr(args, "focus", None)
    chosen = None
    if focus is not None:
        try:
            chosen = focus_vertices(show.rig, shell, [n.strip() for n in focus.split(",") if n.strip()])
        except ValueError as exc:
            raise ConfigError([f"--focus: {exc}"]) from None
    mode = getattr(args, "frame", None) or ("pose" if len(angles) == 1 else "show")
    if mode == "show" and chosen is None:
        return floor, None
    aimed = angles if mode == "pose" else show_angles
    return floor, np.concatenate([framing_points(show.rig, shell, aimed, m, chosen) for m in methods])


def render(args, out, suffix, show, shell, times, angles, methods, width, height, sound=None, report=None,
           sheet: bool = False) -> int:
    """Render and write the output (``sheet``: a contact sheet of ``times``); returns the frame count.
    ``report``: rows of text cells drawn top right."""
    from kinematics import ConfigError
    from skin_preview.images import contact_sheet, text_block, write_frames, write_png
    from skin_preview.render import import_mujoco, render_frames

    floor, aim = camera_points(args, show, shell, methods, angles)  # a bad --focus stops here, nothing written
    import_mujoco()  # before the output's temporary file exists: a signal then stops a plain Python loop
    options = render_options(args, width, height)
    progress = _Progress(len(times), out.name, disable=args.quiet or len(times) < 2)
    frames = render_frames(show.rig, shell, angles, methods, options, frame=floor, aim=aim, on_frame=progress.advance)
    try:
        with progress:
            if suffix == ".png" and sheet:
                sheet = _legend(contact_sheet(list(frames), times), args)  # each tile labelled with its time
                write_png(out, text_block(sheet, report, where="top-right") if report else sheet)
                return len(times)
            timed = _timed((_legend(f, args) for f in frames), times, show, width * len(methods), height, args.curves,
                           report)
            if suffix == ".png":
                write_png(out, next(timed))
                return 1
            return write_frames(out, timed, args.fps, audio=sound)
    except RuntimeError as exc:  # no offscreen GL: one line, and the way out
        raise ConfigError([f"preview: {exc}; or write the deformed shell with --out FILE.npz"]) from None
    finally:
        frames.close()


def _legend(image, args):
    """With --strain: what the colours mean, one line at the bottom right."""
    limit = getattr(args, "strain_limit", None)
    if limit is None:
        return image
    from skin_preview.images import text_block
    from skin_preview.strain_paint import legend_text

    return text_block(image, [[legend_text(limit)]], where="bottom-right")


def _timed(frames, times, show, width: int, height: int, curves: bool, report=None):
    """Each frame with its show time drawn in (bottom left), the report (top right) and, with ``curves``, the
    curve strip under it."""
    from skin_preview.curves import CurveStrip, strip_height
    from skin_preview.images import label, text_block, time_decimals, time_text

    strip = CurveStrip(show.sample, show.duration, show.rig.joint_names, width, strip_height(height)) if curves else None
    decimals = time_decimals(times)
    for frame, t in zip(frames, times):
        frame = label(frame, time_text(float(t), decimals), where="bottom-left")
        if report:
            frame = text_block(frame, report, where="top-right")
        yield strip.under(frame, float(t)) if strip is not None else frame


def report(show, shell, args, print_table: bool = True):
    """Print the --report table (unless ``print_table`` is False); returns its figures for the image: rows of
    text cells, the header then one row per method for the show as written (all joints moving)."""
    from rich.console import Console

    from skin_preview.report import ALL_JOINTS, artifact_report

    times = frame_times(show.duration, args.fps)
    reference = args.compare or "lbs"
    rows, table = artifact_report(show.rig, shell, times, show.sample(times), args.method, reference,
                                  title=f"{show.name}: skinning artifacts of the {show.rig.name} shell, {len(times)} "
                                        f"frames at {args.fps:g} fps; each joint moved alone, then all; min radius "
                                        f"and max bulge relative to rest")
    if print_table:
        Console(width=None if sys.stdout.isatty() else 140, highlight=False).print(table)
    return report_cells([r for r in rows if r.joint == ALL_JOINTS])


def report_cells(rows) -> list[list[str]]:
    """Text cells of :class:`skin_preview.report.ArtifactRow` rows for the image: method, volume change, the
    thinnest cross-section and the largest bulge (each relative to rest), with the show time of the worst."""
    from skin_preview.render import METHOD_TITLES

    cells = [list(REPORT_COLUMNS)]
    for row in rows:
        volume = "open" if row.volume_change is None else f"{100 * row.volume_change:+.1f} %"
        cells.append([METHOD_TITLES.get(row.method, row.method), volume, f"{row.collapse:.2f} @ {row.collapse_t:.2f} s",
                      f"{row.bulge:.2f} @ {row.bulge_t:.2f} s"])
    return cells


class _Progress:
    """A rich progress bar on stderr, one step per rendered frame; silent off a terminal."""

    def __init__(self, total: int, description: str, disable: bool = False):
        from rich.console import Console
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        console = Console(stderr=True)
        self._progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                  TimeRemainingColumn(), console=console, transient=True,
                                  disable=disable or not console.is_terminal)
        self._task = self._progress.add_task(description, total=total)

    def __enter__(self):
        self._progress.__enter__()
        return self

    def __exit__(self, *exc):
        return self._progress.__exit__(*exc)

    def advance(self, _frame: int) -> None:
        self._progress.advance(self._task)
