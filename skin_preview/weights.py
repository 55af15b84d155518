"""Skin weights: which bones move each shell vertex, as ``(V, K)`` index and weight arrays.

Data form
---------
``bone_indices (V, K)`` int64 into the rig's bones (file order) and ``bone_weights (V, K)``
float64 >= 0, each row summing to 1, sorted heaviest first; unused columns have weight 0 and
repeat the row's first bone. This is what :func:`skin_preview.skinning.skin` takes.

Distances are to bone *segments* in the rest pose (``rig.rest()``): bone j runs from its world
origin to its tip ``origin + length * tangent``; a zero-length bone is a point.

- :func:`nearest_weights`: all weight on the nearest bone (the lecture notes' "use only
  nearest bone").
- :func:`blend_weights`: "spatially blend the weights": over the K nearest bones,
  ``w_j = ((d_min + eps) / (d_j + eps)) ** falloff``, normalised, with ``d_j`` the vertex's
  distance to bone j's segment, ``d_min`` the smallest, ``eps`` = DISTANCE_EPS_M. That is
  ``w ∝ 1 / (d + eps) ** falloff`` written relative to the nearest bone so it never overflows.
  A vertex on a joint between two bones (equal distances) gets half of each; ``falloff = 4``
  leaves a bone at twice the nearest distance 1/16 of the nearest one's weight.
- :func:`save_weights` / :func:`load_weights`: ``.npz`` files keyed by bone name, written
  atomically (a temporary file, then ``os.replace``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinematics.files import atomic_path

__all__ = [
    "DISTANCE_EPS_M",
    "DISTANCE_BLOCK_ROWS",
    "WEIGHTS_FORMAT_VERSION",
    "bone_segments",
    "bone_distances",
    "nearest_weights",
    "blend_weights",
    "save_weights",
    "load_weights",
]

#: Added to every distance in the blend: a micrometre, far below any shell's distance from its
#: bones (millimetres and up), so it only matters for a vertex on a bone, where 1 / d ** p
#: would divide by zero (that vertex then follows that bone alone, as it should).
DISTANCE_EPS_M = 1e-6

#: Vertices per block of the (V, B) distance matrix: 32768 x 32 bones x 8 bytes = 8 MiB per
#: temporary, so a million-vertex shell never holds the whole 256 MiB matrix.
DISTANCE_BLOCK_ROWS = 32768

#: Version of the ``.npz`` layout written by :func:`save_weights`.
WEIGHTS_FORMAT_VERSION = 1


# --------------------------------------------------------------------------- distances


def _check_vertices(vertices) -> np.ndarray:
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (V, 3), got {v.shape}")
    if not np.all(np.isfinite(v)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(v))[0])
        raise ValueError(f"vertices: expected finite values, got {v[bad]} at index {bad}")
    return v


def bone_segments(rig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-pose bone segments: origins (B, 3), unit tangents (B, 3), lengths (B,), metres."""
    rest = rig.rest()
    return rest[:, :3, 3].copy(), rest[:, :3, 0].copy(), np.array([b.length for b in rig.bones], dtype=np.float64)


def _distances(v: np.ndarray, origins: np.ndarray, dirs: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(n, 3) points to B segments -> (n, B) distances; points and origins already centred.

    With ``a = (v - o) . dir`` and ``s = clip(a, 0, length)`` the closest point is ``o + s dir`` and
    ``d**2 = |v - o|**2 - 2 s a + s**2``, all from matrix products (no (n, B, 3) temporary).
    """
    vo = v @ origins.T  # (n, B)
    a = v @ dirs.T
    a -= np.einsum("bi,bi->b", origins, dirs)
    s = np.clip(a, 0.0, lengths)
    d2 = np.einsum("ni,ni->n", v, v)[:, None] - 2.0 * vo + np.einsum("bi,bi->b", origins, origins)
    d2 += s * (s - 2.0 * a)
    np.maximum(d2, 0.0, out=d2)
    return np.sqrt(d2, out=d2)


def _blocks(v: np.ndarray, rig):
    """Yield (rows slice, (n, B) distances) over blocks of DISTANCE_BLOCK_ROWS vertices."""
    origins, dirs, lengths = bone_segments(rig)
    centre = origins.mean(axis=0)  # centring keeps |v|**2 - 2 v.o + |o|**2 free of cancellation
    origins = origins - centre
    for start in range(0, len(v), DISTANCE_BLOCK_ROWS):
        rows = slice(start, min(start + DISTANCE_BLOCK_ROWS, len(v)))
        yield rows, _distances(v[rows] - centre, origins, dirs, lengths)


def bone_distances(vertices, rig) -> np.ndarray:
    """Distance of every vertex to every bone segment in the rest pose.

    Parameters
    ----------
    vertices : (V, 3) float64
        Points, world coordinates, metres.
    rig : kinematics.Rig

    Returns
    -------
    distances : (V, B) float64
        Metres; to the point for a zero-length bone. Memory is V * B * 8 bytes: for large
        shells use :func:`blend_weights`, which keeps only the K nearest per block.
    """
    v = _check_vertices(vertices)
    out = np.empty((len(v), rig.n_bones))
    for rows, d in _blocks(v, rig):
        out[rows] = d
    return out


# --------------------------------------------------------------------------- weights


def _check_k(k) -> int:
    if int(k) != k or k < 1:
        raise ValueError(f"k: expected an integer >= 1 influences per vertex, got {k!r}")
    return int(k)


def nearest_weights(vertices, rig, k: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """All of each vertex's weight on its nearest bone segment (the first bone of equal ones).

    Parameters
    ----------
    vertices : (V, 3) float64
        Rest-pose shell vertices, world coordinates, metres.
    rig : kinematics.Rig
    k : int
        Columns of the result, >= 1: column 0 is the nearest bone with weight 1, the other
        ``k - 1`` repeat it with weight 0 (so the arrays match :func:`blend_weights`'s).

    Returns
    -------
    bone_indices : (V, k) int64
    bone_weights : (V, k) float64
    """
    v = _check_vertices(vertices)
    k = _check_k(k)
    nearest = np.empty(len(v), dtype=np.int64)
    for rows, d in _blocks(v, rig):
        nearest[rows] = np.argmin(d, axis=1)
    weights = np.zeros((len(v), k))
    weights[:, 0] = 1.0
    return np.repeat(nearest[:, None], k, axis=1), weights


def blend_weights(vertices, rig, k: int = 4, falloff: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Smooth weights from distances to the K nearest bone segments.

    ``w_j = ((d_min + eps) / (d_j + eps)) ** falloff`` over the ``min(k, B)`` nearest bones,
    normalised to sum to 1 (``eps`` = DISTANCE_EPS_M); see the module docstring. A larger
    ``falloff`` gives sharper joints, a smaller one wider, softer blends that also leak more
    weight to bones farther away. Only the K nearest count, so where the K-th and the next
    bone swap places the weights step by the K-th's (small) share.

    Parameters
    ----------
    vertices : (V, 3) float64
        Rest-pose shell vertices, world coordinates, metres.
    rig : kinematics.Rig
    k : int
        Influences per vertex, >= 1. With more than the rig's B bones, the extra columns are
        zero-weight padding.
    falloff : float
        The exponent p > 0.

    Returns
    -------
    bone_indices : (V, k) int64
        Nearest bone first.
    bone_weights : (V, k) float64
        Heaviest first, rows summing to 1.
    """
    v = _check_vertices(vertices)
    k = _check_k(k)
    falloff = float(falloff)
    if not np.isfinite(falloff) or falloff <= 0.0:
        raise ValueError(f"falloff: expected a positive exponent, got {falloff}")
    B = rig.n_bones
    kb = min(k, B)
    indices = np.empty((len(v), k), dtype=np.int64)
    weights = np.zeros((len(v), k))
    for rows, d in _blocks(v, rig):
        if kb < B:
            near = np.argpartition(d, kb - 1, axis=1)[:, :kb]
            dk = np.take_along_axis(d, near, axis=1)
        else:
            near = np.broadcast_to(np.arange(B), d.shape)
            dk = d
        order = np.argsort(dk, axis=1, kind="stable")
        near = np.take_along_axis(near, order, axis=1)
        dk = np.take_along_axis(dk, order, axis=1)
        w = ((dk[:, :1] + DISTANCE_EPS_M) / (dk + DISTANCE_EPS_M)) ** falloff
        w /= w.sum(axis=1, keepdims=True)
        indices[rows, :kb] = near
        indices[rows, kb:] = near[:, :1]
        weights[rows, :kb] = w
    return indices, weights


# --------------------------------------------------------------------------- files


def save_weights(path, indices, weights, bone_names) -> None:
    """Write skin weights to an ``.npz`` file, atomically.

    The file holds ``bone_indices (V, K)`` int32, ``bone_weights (V, K)`` float64,
    ``bone_names (B,)`` str (what the indices point at, so the file survives a reordered rig)
    and ``format_version`` (WEIGHTS_FORMAT_VERSION). It is written to a temporary file in the
    same folder and moved into place with ``os.replace``: a reader sees the old file or the
    new one, never half of one.

    Parameters
    ----------
    path : str or Path
        Destination, written exactly as given (no suffix added).
    indices : (V, K) int
        Bone indices in [0, len(bone_names)).
    weights : (V, K) float64
        Weights >= 0.
    bone_names : sequence of str, (B,)
        Names of the bones the indices refer to, e.g. ``rig.bone_names``.

    Raises
    ------
    ValueError
        On mismatched shapes, non-finite or negative weights, or indices out of range.
    """
    path = Path(path)
    names = np.array([str(n) for n in bone_names], dtype=str)
    idx = np.asarray(indices)
    w = np.asarray(weights, dtype=np.float64)
    if idx.ndim != 2 or idx.dtype.kind not in "iu":
        raise ValueError(f"indices: expected an integer array of shape (V, K), got {idx.dtype} {idx.shape}")
    if w.shape != idx.shape:
        raise ValueError(f"weights: expected shape (V, K) = {idx.shape} like indices, got {w.shape}")
    if idx.size and (idx.min() < 0 or idx.max() >= len(names)):
        raise ValueError(f"indices: expected values in [0, {len(names)}) for {len(names)} bone names,"
                         f" got [{idx.min()}, {idx.max()}]")
    if not np.all(np.isfinite(w)) or (w.size and w.min() < 0.0):
        raise ValueError("weights: expected finite values >= 0")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, bone_indices=idx.astype(np.int32), bone_weights=w, bone_names=names,
                 format_version=np.array(WEIGHTS_FORMAT_VERSION))


def load_weights(path, rig=None) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """Read skin weights written by :func:`save_weights`.

    Parameters
    ----------
    path : str or Path
        An ``.npz`` file from :func:`save_weights`.
    rig : kinematics.Rig, optional
        When given, the indices are remapped by bone name onto this rig's bone order, so the
        file still fits after bones were reordered or added in the rig file.

    Returns
    -------
    bone_indices : (V, K) int64
        Into the file's bone names, or into ``rig.bone_names`` when a rig is given.
    bone_weights : (V, K) float64
    bone_names : tuple of str
        The names the indices refer to (the rig's when a rig is given).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If it is not a weights file, its arrays do not fit together, or (with a rig) it uses
        a bone the rig does not have. The message names the file and the fix.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such weights file; compute it with `puppetrig weights`"
                                " or set the rig's `shell.weights` to nearest or blend")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {key: data[key] for key in ("bone_indices", "bone_weights", "bone_names", "format_version")}
    except KeyError as exc:
        raise ValueError(f"{path}: not a puppetrig weights file (missing {exc}); write it with save_weights()") from None
    except Exception as exc:  # not a zip / npz at all
        raise ValueError(f"{path}: not a readable .npz weights file ({type(exc).__name__}: {exc})") from exc
    version = int(arrays["format_version"])
    if version != WEIGHTS_FORMAT_VERSION:
        raise ValueError(f"{path}: weights format version {version}, this puppetrig reads"
                         f" {WEIGHTS_FORMAT_VERSION}; recompute the weights")
    idx = arrays["bone_indices"].astype(np.int64)
    w = arrays["bone_weights"].astype(np.float64)
    names = tuple(str(n) for n in arrays["bone_names"])
    if idx.ndim != 2 or w.shape != idx.shape:
        raise ValueError(f"{path}: bone_indices {idx.shape} and bone_weights {w.shape} must both be (V, K)")
    if idx.size and (idx.min() < 0 or idx.max() >= len(names)):
        raise ValueError(f"{path}: bone_indices out of range of its {len(names)} bone names")
    if rig is None:
        return idx, w, names
    lookup = {name: i for i, name in enumerate(rig.bone_names)}
    used = np.unique(idx)
    missing = [names[i] for i in used if names[i] not in lookup]
    if missing:
        raise ValueError(f"{path}: weights use bones {', '.join(missing)} that rig {rig.name!r} does not have;"
                         " recompute the weights for this rig or restore the bones' names")
    remap = np.array([lookup.get(name, 0) for name in names], dtype=np.int64)
    return remap[idx], w, tuple(rig.bone_names)
