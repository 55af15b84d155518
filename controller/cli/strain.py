"""`puppetrig check SHOW --strain`: where the shell stretches or bunches over a show, per bone region.

The show is sampled at STRAIN_FPS (and at its last instant); the shell is skinned as the preview does
(``--method``, DQS by default) and each triangle's principal stretches taken relative to rest
(:mod:`skin_preview.strain`). A bone's region is the vertices whose heaviest weight is that bone's. The
check fails (exit 1, like a failed preflight) when a region stretches beyond ``--max-stretch`` or is
compressed below its inverse. Its options (`--strain`, `--max-stretch`, `--skinning`) are on `check`'s parser;
this module is imported only when they are given, so a plain `check` stays light.
"""

from __future__ import annotations

import sys

import numpy as np

from kinematics import ConfigError

#: Frames per second of show time that the strain check samples: fast joints move < 10 degrees a frame.
STRAIN_FPS = 30.0
#: The default limit: foam and latex skins tear or wrinkle past about 30 % stretch.
DEFAULT_MAX_STRETCH = 1.3


def check_strain_arguments(args, path) -> float | None:
    """The --max-stretch limit (None: the rig's), or None without `--strain`; a ConfigError for a stray or bad
    option. Callers tell the two Nones apart by `args.strain`."""
    if not getattr(args, "strain", False):
        if getattr(args, "max_stretch", None) is not None:
            raise ConfigError([f"--max-stretch: the limit of --strain; add --strain (puppetrig check {path} "
                               f"--strain --max-stretch {args.max_stretch:g})"])
        return None
    limit = args.max_stretch  # None: the rig's shell.max_stretch, read in run_strain_check
    if limit is not None and not (np.isfinite(limit) and limit > 1.0):
        raise ConfigError([f"--max-stretch: expected a stretch ratio > 1 (e.g. {DEFAULT_MAX_STRETCH}), got {limit:g}"])
    return None if limit is None else float(limit)


def show_times(duration: float) -> np.ndarray:
    """Sample times over a show, s: every 1 / STRAIN_FPS and the end."""
    times = np.arange(0.0, max(duration, 0.0), 1.0 / STRAIN_FPS)
    return np.append(times, duration) if duration > 0 else np.zeros(1)


def strain_table(rig_name: str, rows, limit: float, method: str):
    from rich.table import Table

    table = Table(title=f"{rig_name}: shell strain by bone region ({method}, limit {limit:g}x stretch, "
                        f"{1 / limit:.2f}x compression)", title_justify="left")
    for col in ("bone", "vertices", "max stretch", "at (s)", "max compression", "at (s)", "verdict"):
        table.add_column(col, justify="left" if col in ("bone", "verdict") else "right")
    for r in rows:
        over = [word for word, bad in (("stretch", r.max_stretch > limit), ("compression", r.min_stretch < 1 / limit))
                if bad]
        table.add_row(r.bone, str(r.vertices), f"{r.max_stretch:.3f}", f"{r.max_stretch_t:.2f}",
                      f"{r.min_stretch:.3f}", f"{r.min_stretch_t:.2f}",
                      f"[red]over: {', '.join(over)}[/red]" if over else "ok")
    return table


def rig_limit(rig, limit: float | None = None) -> float:
    """`limit` (from --max-stretch), or the rig's `shell.max_stretch` (DEFAULT_MAX_STRETCH without a shell block)."""
    if limit is not None:
        return float(limit)
    return float(rig.shell.max_stretch) if rig.shell is not None else DEFAULT_MAX_STRETCH


def run_strain_check(show, limit: float | None = None, method: str = "dqs", console=None) -> int:
    """Print the strain table of a show's shell; 0 when every region is within the limit (None: the rig's
    shell.max_stretch), 1 otherwise."""
    from rich.console import Console

    from skin_preview.shell import shell_for
    from skin_preview.strain import strain_by_bone

    rig = show.rig
    limit = rig_limit(rig, limit)
    shell = shell_for(rig)
    times = show_times(show.duration)
    rows = strain_by_bone(rig, shell, times, show.sample(times), method=method)
    console = console or Console(width=None if sys.stdout.isatty() else 140, highlight=False)
    console.print(strain_table(rig.name, rows, limit, method))
    bad = [r.bone for r in rows if r.max_stretch > limit or r.min_stretch < 1 / limit]
    if bad:
        console.print(f"strain: FAILED: {', '.join(bad)} past {limit:g}x (or below {1 / limit:.2f}x)", style="red")
        return 1
    console.print(f"strain: passed: every region within {limit:g}x stretch and {1 / limit:.2f}x compression")
    return 0
