"""Where two skinning methods part most over a show: the moment a DQS | LBS picture should show.

Data form: show ``times (T,)`` seconds and ``angles (T, J)`` radians (``Show.sample(times)``); the
difference of a frame is the largest distance (metres) between a vertex skinned by one method and the
same vertex skinned by the other. LBS and DQS agree on a pure bend of one bone pair up to a bulge and
part most where a joint twists (LBS's "candy wrapper" collapses the shell toward the bone).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from kinematics import Rig

from skin_preview.shell import ShellMesh
from skin_preview.skinning import skin

__all__ = ["largest_difference_time", "method_differences"]

#: Frames skinned at once: (chunk, V, 3) float64 per method stays a few MB for a 10k-vertex shell.
CHUNK = 32


def method_differences(rig: Rig, shell: ShellMesh, angles, methods: Sequence[str] = ("dqs", "lbs")) -> np.ndarray:
    """Per frame, the largest vertex distance (m) between ``methods[0]`` and ``methods[1]``: ``(T,)``."""
    angles = np.atleast_2d(np.asarray(angles, dtype=np.float64))
    a, b = methods
    rest = rig.rest()
    out = np.zeros(len(angles))
    if not shell.n_vertices:
        return out
    for start in range(0, len(angles), CHUNK):
        posed = rig.forward(angles[start:start + CHUNK])
        one, two = (skin(shell.vertices, shell.bone_indices, shell.bone_weights, rest, posed, m) for m in (a, b))
        out[start:start + len(posed)] = np.linalg.norm(one - two, axis=-1).max(axis=-1)
    return out


def largest_difference_time(rig: Rig, shell: ShellMesh, show_times, angles,
                            methods: Sequence[str] = ("dqs", "lbs")) -> float:
    """The show time (s) among ``show_times (T,)`` (posed by ``angles (T, J)``) where ``methods`` differ
    most (:func:`method_differences`); the earliest such time on a tie, the first time when they never differ.

    >>> t = largest_difference_time(rig, shell, times, show.sample(times))   # DQS against LBS
    """
    times = np.asarray(show_times, dtype=np.float64).reshape(-1)
    if len(times) != len(np.atleast_2d(angles)) or not len(times):
        raise ValueError(f"show_times and angles: expected the same positive number of frames, got {len(times)} "
                         f"and {len(np.atleast_2d(angles))}")
    return float(times[int(np.argmax(method_differences(rig, shell, angles, methods)))])
