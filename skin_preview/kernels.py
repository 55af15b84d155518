"""The compiled skinning route's entry points: DQS and LBS of F frames, ``(V, 3)`` / ``(V, K)`` float64.

Data form
---------
- ``vertices (V, 3)``, ``normals (V, 3)`` float64: the rest-pose shell, metres, and its normals.
- ``idx (V, K)`` intp bone indices, ``w (V, K)`` float64 weights: each vertex's K influences.
- ``rest (B, 4, 4)``, ``frames (F, B, 4, 4)`` float64: rigid bone-local -> world matrices.
- per frame and bone, the skinning transform ``S_j = M~_j M_j^-1`` as
  ``bone_dq (F, B, 8)`` unit dual quaternions (real w, x, y, z, dual w, x, y, z) with the
  hemisphere table ``sign (F, B, B)`` (+-1; -1 where bone b's real part lies in the other
  hemisphere from bone a's), or as ``affine (F, B, 12)`` row-major ``[R | t]`` entries for LBS.
- outputs ``(F, V, 3)`` float64, written into arrays allocated here.

The loops themselves are :mod:`skin_preview.compiled` (numba, ``fastmath=False``): what
:mod:`skin_preview.blend` computes, per vertex instead of per block, equal to it within 1e-12,
checking the inputs in the same pass. This module prepares the inputs, spreads the loops over
threads, and falls back to the numpy route. A failed check raises :class:`InvalidInput`, which
names no detail: ``skinning.skin`` then runs its numpy checks, whose ValueError says what was
expected and what was found.

numba is imported on first use, not with this module (``import skin_preview`` stays light):
``HAVE_NUMBA`` is looked up, and numba imported, the first time it is read. Without numba
(``HAVE_NUMBA`` False) the same entry points run the numpy route, unchecked.

Threads
-------
``threads=None`` uses numba's pool size (``numba.get_num_threads()``: the core count unless
``NUMBA_NUM_THREADS`` or ``numba.set_num_threads`` say otherwise); ``threads=1`` runs the serial
kernel on the calling thread. Calls of fewer than PARALLEL_MIN_ROWS vertex-frames run serially.

More threads run by one of two schedulers (``scheduler=``):

``"pool"`` (the default)
    The serial kernels (``nogil``) on chunks of the shell, taken one at a time from a shared
    counter by the calling thread and ``threads - 1`` Python worker threads. A worker that the
    OS has not scheduled yet is simply left out (its queued task is cancelled), so the call
    never waits for a core that another process holds.
``"prange"``
    numba's ``parallel=True`` kernels, one ``prange`` over chunks, on numba's threading layer,
    ``numba.set_num_threads(threads)`` for the call (restored after).

Measured on this 2-core machine, 100k-vertex DQS (serial: 3.6 ms): with both cores free, pool
2.06 ms, prange 1.89 ms on the OpenMP layer (what numba picks here), 3.83 ms on its workqueue
layer; with another process keeping both cores busy, pool ~3.9 ms (serial speed), prange
12-22 ms on OpenMP, whose static split and join wait for the thread that has no core. Hence
the default. numba's TBB layer degrades gracefully too, but a pip-installed ``tbb`` is
usually not on the loader's path (numba issue #6108); set ``NUMBA_THREADING_LAYER`` to pick a
layer. The workqueue layer aborts the process on two parallel launches at once, so prange
calls here take a lock. Don't mix the two schedulers in one process: OpenMP's idle workers
spin for a while after each prange call, and a pool call right after one ran at one-thread
speed (3.84 ms against 2.02 ms).

OpenBLAS pitfall
----------------
numpy's OpenBLAS keeps its worker threads spinning (yielding) for a long while after a
multi-threaded call (a gemm or gemv above its threading threshold, e.g. ``(V, K) @ (K,)`` row
sums over 1M vertices, or libigl's ``lbs_matrix(V, W) @ T``), and they share the cores with
whatever runs next. The issue saw a threaded numba kernel run 20x slower after one. Here, on
100k-vertex DQS with both cores free: the pool scheduler fell back to one-thread speed
(3.9 ms against 2.0 ms, for at least the next 40 calls after a single 600x600 gemm), prange
on OpenMP ran 3-5x slower (5.5-10.5 ms against 1.91 ms, a gemm before each call). This route
therefore calls no BLAS at all: the matrix checks, skinning transforms, quaternions and the
hemisphere table are computed by :func:`bone_dualquats` / :func:`bone_affines` in compiled
loops, and the checks on the shell run inside the kernels. Code of the caller's own that
runs large matrix products in the same process should keep BLAS to one thread
(``threadpoolctl.threadpool_limits(1, "blas")`` around them: 2.0-2.2 ms again in both
cases above; or ``OPENBLAS_NUM_THREADS=1``); tests/benchmarks/bench_skinning.py measures all three.
"""

from __future__ import annotations

import itertools
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from kinematics.dualquat import dq_from_rt_impl
from kinematics.rotation_matrix import quat_from_matrix_impl

from skin_preview.blend import skin_frame_blended, skinning_transforms

__all__ = [
    "HAVE_NUMBA",
    "PARALLEL_MIN_ROWS",
    "SCHEDULERS",
    "InvalidInput",
    "bone_affines",
    "bone_dualquats",
    "dqs",
    "hemisphere_signs",
    "lbs",
    "resolve_threads",
]

#: How calls on more than one thread are spread (see "Threads" above).
SCHEDULERS = ("pool", "prange")

#: Below this many vertex-frames a call runs on one thread. Handing work to a second thread
#: costs ~50-100 us (a wake-up and a few dispatches), what the serial DQS kernel needs for
#: ~2k vertices; at 10k vertices 2 threads took 0.25 ms against 0.36 ms on one.
PARALLEL_MIN_ROWS = 8192


class InvalidInput(ValueError):
    """A compiled check failed; ``skinning.skin``'s numpy checks then say which and where."""


#: One prange launch at a time (numba's workqueue layer aborts the process on concurrent ones).
_PRANGE_LOCK = threading.Lock()

#: The "pool" scheduler's worker threads, made on first use and grown when more are asked for.
_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0
_POOL_LOCK = threading.Lock()


# --------------------------------------------------------------------------- numba, on first use


def _have_numba() -> bool:
    """``HAVE_NUMBA``: whether numba imports. The first call finds out by importing skin_preview.compiled."""
    global HAVE_NUMBA
    try:
        return HAVE_NUMBA
    except NameError:
        try:
            from skin_preview import compiled  # noqa: F401 - imports numba (~0.2 s): only once it is needed
        except ImportError:
            HAVE_NUMBA = False
        else:
            HAVE_NUMBA = True
        return HAVE_NUMBA


def __getattr__(name: str):
    # PEP 562: ``kernels.HAVE_NUMBA`` read before anything here has needed numba.
    if name == "HAVE_NUMBA":
        return _have_numba()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# --------------------------------------------------------------------------- helpers


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only C-contiguous view (a copy only when not contiguous): one numba signature for all."""
    view = np.ascontiguousarray(a).view()
    view.flags.writeable = False
    return view


def resolve_threads(threads: int | None) -> int:
    """The thread count a call will use: ``None`` -> numba's current pool size (1 without numba).

    Raises
    ------
    ValueError
        If ``threads`` is not an integer in ``[1, NUMBA_NUM_THREADS]`` (1 without numba).
    """
    if _have_numba():
        import numba

        limit, default = numba.config.NUMBA_NUM_THREADS, numba.get_num_threads()
    else:
        limit, default = 1, 1
    if threads is None:
        return default
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or not 1 <= threads <= limit:
        raise ValueError(f"threads: expected an integer in [1, {limit}] (NUMBA_NUM_THREADS), got {threads!r}")
    return int(threads)


def _chunk_rows(V: int, n_threads: int) -> int:
    """Vertices per job: about four jobs per thread and frame, so a late thread costs little."""
    return max(2048, -(-V // (4 * n_threads)))


def _workers(n: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_SIZE
    with _POOL_LOCK:
        if _POOL is None or _POOL_SIZE < n:
            if _POOL is not None:
                _POOL.shutdown(wait=False)
            _POOL, _POOL_SIZE = ThreadPoolExecutor(max_workers=n, thread_name_prefix="skin-kernel"), n
        return _POOL


def _run_pool(rows, V: int, F: int, n_threads: int) -> int:
    """``rows(f, start, stop) -> bad`` over all chunks of all frames, on this thread and n_threads - 1 workers."""
    chunk = _chunk_rows(V, n_threads)
    n_chunks = -(-V // chunk)
    n_jobs = F * n_chunks
    jobs = itertools.count()  # next() is atomic under the GIL

    def work() -> int:
        while True:
            job = next(jobs)
            if job >= n_jobs:
                return -1
            f, c = divmod(job, n_chunks)
            bad = rows(f, c * chunk, min((c + 1) * chunk, V))
            if bad >= 0:
                return bad

    pool = _workers(n_threads - 1)
    helpers = [pool.submit(work) for _ in range(n_threads - 1)]
    bad = work()
    for helper in helpers:
        if not helper.cancel():  # cancelled: it never started, and all jobs are done
            bad = max(bad, helper.result())
    return bad


def _run(serial, rows, parallel, args: tuple, V: int, F: int, n_threads: int, scheduler: str) -> int:
    if n_threads == 1 or V * F < PARALLEL_MIN_ROWS:
        return serial(*args)
    if scheduler == "pool":
        return _run_pool(rows, V, F, n_threads)
    import numba

    with _PRANGE_LOCK:
        previous = numba.get_num_threads()
        numba.set_num_threads(n_threads)
        try:
            return parallel(*args, _chunk_rows(V, n_threads))
        finally:
            numba.set_num_threads(previous)


def _check_scheduler(scheduler: str) -> None:
    if scheduler not in SCHEDULERS:
        raise ValueError(f"scheduler: expected one of {', '.join(map(repr, SCHEDULERS))}, got {scheduler!r}")


def _as_frames(rest, posed) -> tuple[np.ndarray, np.ndarray]:
    rest = np.asarray(rest, dtype=np.float64)
    posed = np.asarray(posed, dtype=np.float64)
    if rest.ndim != 3 or rest.shape[1:] != (4, 4) or posed.ndim != 4 or posed.shape[1:] != rest.shape:
        raise ValueError(f"rest, posed: expected shapes (B, 4, 4) and (F, B, 4, 4), got {rest.shape} and {posed.shape}")
    return rest, posed


def hemisphere_signs(bone_dq: np.ndarray) -> np.ndarray:
    """``sign[..., a, b] = -1`` where ``q_r,a . q_r,b < 0``, else 1: (..., B, 8) -> (..., B, B) float64.

    The table with which both routes flip each influence into the hemisphere of the vertex's
    heaviest bone (Kavan et al. 2008). A ``B x 4 @ 4 x B`` product: tiny, single-threaded BLAS.
    """
    real = bone_dq[..., :4]
    return np.where(real @ np.swapaxes(real, -1, -2) < 0.0, -1.0, 1.0)


# --------------------------------------------------------------------------- entry points


def bone_dualquats(rest, posed, atol: float) -> tuple[np.ndarray, np.ndarray]:
    """The skinning transforms ``S_j = M~_j M_j^-1`` as dual quaternions, and their hemisphere table.

    Parameters
    ----------
    rest : (B, 4, 4) float64
        Rigid rest-pose world matrices ``M_j``.
    posed : (F, B, 4, 4) float64
        Rigid posed world matrices ``M~_j``, F frames.
    atol : float
        How far from rigid a matrix may be (kinematics.rotation_matrix.ORTHONORMAL_ATOL).

    Returns
    -------
    bone_dq : (F, B, 8) float64
        Unit dual quaternions (real w, x, y, z, dual w, x, y, z), ``q_r.w >= 0``.
    sign : (F, B, B) float64
        :func:`hemisphere_signs` of ``bone_dq``.

    Raises
    ------
    InvalidInput
        If a matrix is not finite and rigid within ``atol`` (compiled route only).
    """
    rest, posed = _as_frames(rest, posed)
    F, B = posed.shape[:2]
    if not _have_numba():
        R, t = skinning_transforms(rest, posed)
        bone_dq = dq_from_rt_impl(quat_from_matrix_impl(R), t)
        return bone_dq, hemisphere_signs(bone_dq)
    from skin_preview import compiled

    bone_dq, sign = np.empty((F, B, 8)), np.empty((F, B, B))
    if not compiled.prep_dq(_frozen(rest), _frozen(posed), float(atol), bone_dq, sign):
        raise InvalidInput("rest or posed: not finite rigid transforms")
    return bone_dq, sign


def bone_affines(rest, posed, atol: float) -> np.ndarray:
    """The skinning transforms ``S_j = M~_j M_j^-1`` as row-major ``[R | t]``: (F, B, 12) float64.

    Parameters and errors as for :func:`bone_dualquats`.
    """
    rest, posed = _as_frames(rest, posed)
    F, B = posed.shape[:2]
    if not _have_numba():
        R, t = skinning_transforms(rest, posed)
        return np.concatenate([R, t[..., None]], axis=-1).reshape(F, B, 12)
    from skin_preview import compiled

    affine = np.empty((F, B, 12))
    if not compiled.prep_affine(_frozen(rest), _frozen(posed), float(atol), affine):
        raise InvalidInput("rest or posed: not finite rigid transforms")
    return affine


def _prepare(idx, w, vertices, normals, F: int):
    V = vertices.shape[0]
    out_v = np.empty((F, V, 3))
    if normals is None:
        normals, out_n = np.empty((0, 3)), np.empty((F, 0, 3))
    else:
        out_n = np.empty((F, V, 3))
    inputs = (_frozen(np.asarray(idx, dtype=np.intp)), _frozen(np.asarray(w, dtype=np.float64)),
              _frozen(np.asarray(vertices, dtype=np.float64)), _frozen(np.asarray(normals, dtype=np.float64)))
    return inputs, out_v, out_n


def dqs(bone_dq, sign, idx, w, vertices, normals=None, *, zero_sum: float = 1e-12, threads: int | None = None,
        scheduler: str = "pool"):
    """Dual-quaternion skinning of F frames of one shell (Kavan et al. 2008, Algorithm 1).

    Parameters
    ----------
    bone_dq : (F, B, 8) float64
        Per frame, the bones' skinning transforms as unit dual quaternions (real w, x, y, z,
        dual w, x, y, z), e.g. from :func:`bone_dualquats`.
    sign : (F, B, B) float64
        Their :func:`hemisphere_signs`.
    idx : (V, K) int
        Bone indices in ``[0, B)``.
    w : (V, K) float64
        Weights >= 0 whose rows sum to at least ``zero_sum`` (any positive sum: DQS is
        invariant to a row's scale).
    vertices : (V, 3) float64
        Rest-pose points, metres.
    normals : (V, 3) float64, optional
        Rest-pose normals, rotated along.
    zero_sum : float
        skinning.ZERO_WEIGHT_SUM.
    threads : int, optional
        See the module docstring; the numpy fallback runs on the calling thread.
    scheduler : {"pool", "prange"}
        How more than one thread is used; see the module docstring.

    Returns
    -------
    out_v : (F, V, 3) float64
    out_n : (F, V, 3) float64, or None without ``normals``

    Raises
    ------
    InvalidInput
        If an index, weight, vertex or normal fails the checks above (compiled route only).
    """
    n_threads = resolve_threads(threads)
    _check_scheduler(scheduler)
    bone_dq, sign = np.asarray(bone_dq, dtype=np.float64), np.asarray(sign, dtype=np.float64)
    if bone_dq.ndim != 3 or bone_dq.shape[2] != 8 or sign.shape != bone_dq.shape[:2] + bone_dq.shape[1:2]:
        raise ValueError(
            f"bone_dq, sign: expected shapes (F, B, 8) and (F, B, B), got {bone_dq.shape} and {sign.shape}")
    F = bone_dq.shape[0]
    if not _have_numba():
        return _numpy_frames("dqs", bone_dq, idx, w, vertices, normals)
    from skin_preview import compiled

    with_normals = normals is not None
    (idx, w, vertices, normals), out_v, out_n = _prepare(idx, w, vertices, normals, F)
    bone_dq, sign, zero_sum = _frozen(bone_dq), _frozen(sign), float(zero_sum)
    args = (bone_dq, sign, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum)
    one = compiled.one_hemisphere(sign)
    frames = [(bone_dq[f], sign[f], one[f], out_v[f], out_n[f]) for f in range(F)]

    def rows(f: int, start: int, stop: int) -> int:
        dq_f, sign_f, one_f, out_v_f, out_n_f = frames[f]
        return compiled.dqs_rows(dq_f, sign_f, one_f, idx, w, vertices, normals, out_v_f, out_n_f, start, stop,
                                 with_normals, zero_sum)

    bad = _run(compiled.dqs_serial, rows, compiled.dqs_parallel, args, vertices.shape[0], F, n_threads, scheduler)
    if bad >= 0:
        raise InvalidInput(f"vertex {bad}: an index, weight, position or normal failed the checks")
    return out_v, (out_n if with_normals else None)


def lbs(affine, idx, w, vertices, normals=None, *, zero_sum: float = 1e-12, sum_atol: float = 1e-12,
        degenerate: float = 1e-12, threads: int | None = None, scheduler: str = "pool"):
    """Linear-blend skinning of F frames of one shell.

    Parameters
    ----------
    affine : (F, B, 12) float64
        Per frame, the bones' skinning transforms ``[R | t]`` as row-major 3x4 entries, e.g.
        from :func:`bone_affines`.
    idx, w, vertices, normals, zero_sum, threads, scheduler
        As for :func:`dqs`; a row of ``w`` whose sum is off 1 by more than ``sum_atol``
        (skinning.WEIGHT_SUM_ATOL) is divided by it.
    degenerate : float
        blend.DEGENERATE_NORMAL: normals go by the cofactor (inverse transpose) of the
        blended 3x3, renormalised to the input length, and come back zero where that image is
        shorter than ``degenerate`` times the input length.

    Returns
    -------
    out_v : (F, V, 3) float64
    out_n : (F, V, 3) float64, or None without ``normals``

    Raises
    ------
    InvalidInput
        As for :func:`dqs`.
    """
    n_threads = resolve_threads(threads)
    _check_scheduler(scheduler)
    affine = np.asarray(affine, dtype=np.float64)
    if affine.ndim != 3 or affine.shape[2] != 12:
        raise ValueError(f"affine: expected shape (F, B, 12), got {affine.shape}")
    F = affine.shape[0]
    if not _have_numba():
        return _numpy_frames("lbs", affine, idx, w, vertices, normals, sum_atol)
    from skin_preview import compiled

    with_normals = normals is not None
    (idx, w, vertices, normals), out_v, out_n = _prepare(idx, w, vertices, normals, F)
    affine, tail = _frozen(affine), (with_normals, float(zero_sum), float(sum_atol), float(degenerate))
    args = (affine, idx, w, vertices, normals, out_v, out_n, *tail)
    frames = [(affine[f], out_v[f], out_n[f]) for f in range(F)]

    def rows(f: int, start: int, stop: int) -> int:
        affine_f, out_v_f, out_n_f = frames[f]
        return compiled.lbs_rows(affine_f, idx, w, vertices, normals, out_v_f, out_n_f, start, stop, *tail)

    bad = _run(compiled.lbs_serial, rows, compiled.lbs_parallel, args, vertices.shape[0], F, n_threads, scheduler)
    if bad >= 0:
        raise InvalidInput(f"vertex {bad}: an index, weight, position or normal failed the checks")
    return out_v, (out_n if with_normals else None)


def _numpy_frames(method: str, per_bone: np.ndarray, idx, w, vertices, normals, sum_atol: float = 1e-12):
    """The numpy route (skin_preview.blend), frame by frame."""
    idx = np.asarray(idx, dtype=np.intp)
    w = np.asarray(w, dtype=np.float64)
    total = w.sum(axis=1, keepdims=True)
    off = np.abs(total - 1.0) > sum_atol
    if np.any(off):
        w = np.where(off, w / np.where(off, total, 1.0), w)
    vertices = np.asarray(vertices, dtype=np.float64)
    F, V = per_bone.shape[0], vertices.shape[0]
    out_v = np.empty((F, V, 3))
    out_n = np.empty((F, V, 3)) if normals is not None else None
    for f in range(F):
        skin_frame_blended(method, per_bone[f], vertices, normals, idx, w, out_v[f],
                           None if out_n is None else out_n[f])
    return out_v, out_n
