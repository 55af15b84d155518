"""Compiled skinning kernels (numba): DQS and LBS in one pass per vertex, ``(V, 3)`` / ``(V, K)`` float64.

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

What the kernels compute is :mod:`skin_preview.skinning`'s numpy route, per vertex instead of
per block (Kavan, Collins, Zara, O'Sullivan, "Geometric Skinning with Approximate Dual
Quaternion Blending", ACM TOG 27(4), 2008, Algorithm 1, for DQS): the same operations in the
same order with ``fastmath=False`` (no reassociation, no fused multiply-adds), so the two
routes agree to rounding (the tests hold them to 1e-12). One pass over the shell, ~112 bytes
of memory traffic per vertex and no temporaries, where the numpy route makes ~20 passes.

The kernels also check what the numpy route checks, in the same pass: indices in ``[0, B)``,
weights finite and >= 0 with a row sum >= ``zero_sum``, vertices and normals finite; and
:func:`bone_dualquats` / :func:`bone_affines` check the matrices (finite, bottom row
``[0, 0, 0, 1]`` and orthonormal within ``atol``, det > 0). A failed check raises
:class:`InvalidInput`, which names no detail: ``skinning.skin`` then runs its numpy checks,
whose ValueError says what was expected and what was found.

Weights: LBS divides a row by its sum where that is off 1 by more than ``sum_atol``, as the
numpy route does. DQS never needs to: ``c = b / |b_r|`` is the same for any positive multiple
of a row's weights.

Without numba (``HAVE_NUMBA`` False) the same entry points run the numpy route, unchecked.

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

Compilation
-----------
``@njit(cache=True)``: the first call of each kernel compiles it and stores the machine code in
``__pycache__`` beside this file. On this 2-core machine all that skin() needs takes ~8 s
(DQS ~4.3 s with the bone preparation and ~1 s more for the pool's entry point, LBS ~1.6 s
and ~0.9 s); the prange kernels, compiled only when asked for, ~4 s and ~2.6 s more. Later
processes load them from there: ~0.5 s at the first call, then nothing. Inputs are passed as
read-only C-contiguous views, so writable and read-only arrays share one compiled signature.
"""

from __future__ import annotations

import itertools
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

try:  # numba is optional: without it the numpy route does the same work, slower
    import numba
    from numba import njit, prange
except ImportError:  # pragma: no cover - the tests cover it by monkeypatching HAVE_NUMBA
    numba = None
    HAVE_NUMBA = False
else:
    HAVE_NUMBA = True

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


# --------------------------------------------------------------------------- numba kernels

if HAVE_NUMBA:

    @njit(cache=True, fastmath=False, nogil=True)
    def _rigid_ok(M, atol):
        """Finite, bottom row [0, 0, 0, 1] and an orthonormal, proper 3x3 within atol, for (n, 4, 4) M."""
        for b in range(M.shape[0]):
            for i in range(4):
                for j in range(4):
                    if not np.isfinite(M[b, i, j]):
                        return False
            if (abs(M[b, 3, 0]) > atol or abs(M[b, 3, 1]) > atol or abs(M[b, 3, 2]) > atol
                    or abs(M[b, 3, 3] - 1.0) > atol):
                return False
            for i in range(3):
                for j in range(3):
                    g = M[b, 0, i] * M[b, 0, j] + M[b, 1, i] * M[b, 1, j] + M[b, 2, i] * M[b, 2, j]
                    if abs(g - (1.0 if i == j else 0.0)) > atol:
                        return False
            det = (M[b, 0, 0] * (M[b, 1, 1] * M[b, 2, 2] - M[b, 1, 2] * M[b, 2, 1])
                   - M[b, 0, 1] * (M[b, 1, 0] * M[b, 2, 2] - M[b, 1, 2] * M[b, 2, 0])
                   + M[b, 0, 2] * (M[b, 1, 0] * M[b, 2, 1] - M[b, 1, 1] * M[b, 2, 0]))
            if det < 0.0:
                return False
        return True

    @njit(cache=True, fastmath=False, nogil=True)
    def _skinning_rt(rest, posed, f, b, S):
        """S (3, 4) = [R | t] of posed[f, b] @ inv(rest[b]) = [P_R R_r^T | P_t - P_R R_r^T t_r]."""
        for i in range(3):
            for j in range(3):
                S[i, j] = posed[f, b, i, 0] * rest[b, j, 0] + posed[f, b, i, 1] * rest[b, j, 1] + \
                    posed[f, b, i, 2] * rest[b, j, 2]
        for i in range(3):
            S[i, 3] = posed[f, b, i, 3] - (S[i, 0] * rest[b, 0, 3] + S[i, 1] * rest[b, 1, 3] + S[i, 2] * rest[b, 2, 3])

    @njit(cache=True, fastmath=False, nogil=True)
    def _prep_dq(rest, posed, atol, dq, sign):
        """bone_dq (F, B, 8) and sign (F, B, B) from rest (B, 4, 4), posed (F, B, 4, 4); False if not rigid."""
        if not _rigid_ok(rest, atol):
            return False
        for f in range(posed.shape[0]):
            if not _rigid_ok(posed[f], atol):
                return False
        S = np.empty((3, 4))
        Kq = np.empty((4, 4))
        for f in range(posed.shape[0]):
            for b in range(posed.shape[1]):
                _skinning_rt(rest, posed, f, b, S)
                # kinematics.quat.quat_from_matrix_impl: K = 4 q q^T (Markley 2008, Shepperd 1978);
                # take the column with the largest diagonal (the first of equal ones), w >= 0.
                r00, r01, r02 = S[0, 0], S[0, 1], S[0, 2]
                r10, r11, r12 = S[1, 0], S[1, 1], S[1, 2]
                r20, r21, r22 = S[2, 0], S[2, 1], S[2, 2]
                k01 = r21 - r12
                k02 = r02 - r20
                k03 = r10 - r01
                k12 = r01 + r10
                k13 = r02 + r20
                k23 = r12 + r21
                Kq[0, 0] = 1.0 + r00 + r11 + r22
                Kq[1, 1] = 1.0 + r00 - r11 - r22
                Kq[2, 2] = 1.0 - r00 + r11 - r22
                Kq[3, 3] = 1.0 - r00 - r11 + r22
                Kq[0, 1] = Kq[1, 0] = k01
                Kq[0, 2] = Kq[2, 0] = k02
                Kq[0, 3] = Kq[3, 0] = k03
                Kq[1, 2] = Kq[2, 1] = k12
                Kq[1, 3] = Kq[3, 1] = k13
                Kq[2, 3] = Kq[3, 2] = k23
                c = 0
                for i in range(1, 4):
                    if Kq[i, i] > Kq[c, c]:
                        c = i
                qw, qx, qy, qz = Kq[0, c], Kq[1, c], Kq[2, c], Kq[3, c]
                n = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
                qw /= n
                qx /= n
                qy /= n
                qz /= n
                if qw < 0.0:
                    qw, qx, qy, qz = -qw, -qx, -qy, -qz
                tx, ty, tz = S[0, 3], S[1, 3], S[2, 3]
                dq[f, b, 0] = qw
                dq[f, b, 1] = qx
                dq[f, b, 2] = qy
                dq[f, b, 3] = qz
                # q_d = 1/2 (0, t) r (kinematics.dualquat.dq_from_rt_impl)
                dq[f, b, 4] = -0.5 * (tx * qx + ty * qy + tz * qz)
                dq[f, b, 5] = 0.5 * (qw * tx + ty * qz - tz * qy)
                dq[f, b, 6] = 0.5 * (qw * ty + tz * qx - tx * qz)
                dq[f, b, 7] = 0.5 * (qw * tz + tx * qy - ty * qx)
            for a in range(posed.shape[1]):
                for b in range(posed.shape[1]):
                    d = dq[f, a, 0] * dq[f, b, 0] + dq[f, a, 1] * dq[f, b, 1] + dq[f, a, 2] * dq[f, b, 2] + \
                        dq[f, a, 3] * dq[f, b, 3]
                    sign[f, a, b] = -1.0 if d < 0.0 else 1.0
        return True

    @njit(cache=True, fastmath=False, nogil=True)
    def _prep_affine(rest, posed, atol, affine):
        """affine (F, B, 12) row-major [R | t] from rest (B, 4, 4), posed (F, B, 4, 4); False if not rigid."""
        if not _rigid_ok(rest, atol):
            return False
        for f in range(posed.shape[0]):
            if not _rigid_ok(posed[f], atol):
                return False
        S = np.empty((3, 4))
        for f in range(posed.shape[0]):
            for b in range(posed.shape[1]):
                _skinning_rt(rest, posed, f, b, S)
                for i in range(3):
                    for j in range(4):
                        affine[f, b, 4 * i + j] = S[i, j]
        return True

    @njit(cache=True, fastmath=False, nogil=True)
    def _dqs_rows(bone_dq, sign, one_hemisphere, idx, w, vertices, normals, out_v, out_n, start, stop, with_normals,
                  zero_sum):
        """DQS of vertices [start, stop) for one frame; returns the first vertex that fails a check, or -1.

        ``one_hemisphere``: every entry of ``sign`` is +1 (all bones' real parts have pairwise
        dots >= 0, the usual case), so no influence flips whichever is heaviest. Skipping that
        search and lookup gives the same numbers and saves ~15%: the lookup waits on the
        search, and the blend on the lookup.

        Checks, each one compare: an index is in [0, B) (as unsigned), a weight is >= 0 (which
        NaN is not), a row sums to >= zero_sum, and the result is finite: a non-finite vertex,
        normal or weight (an infinite one gives inf * 0 in the normalisation) makes it NaN or
        inf. (Finite inputs whose result overflows are reported too; skin() then takes the
        numpy route, which finds nothing wrong and skins them there.)
        """
        n_bones = np.uint64(bone_dq.shape[0])
        K = idx.shape[1]
        for v in range(start, stop):
            pivot = 0
            if not one_hemisphere:
                # the heaviest influence (the first of equal ones) is the hemisphere's pivot
                k_max = 0
                w_max = w[v, 0]
                for k in range(1, K):
                    if w[v, k] > w_max:
                        w_max = w[v, k]
                        k_max = k
                pivot = idx[v, k_max]
                if np.uint64(pivot) >= n_bones:
                    return v
            s = 0.0
            b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = 0.0
            for k in range(K):
                j = idx[v, k]
                x = w[v, k]
                if np.uint64(j) >= n_bones or not x >= 0.0:
                    return v
                s += x
                c = x if one_hemisphere else x * sign[pivot, j]
                b0 += bone_dq[j, 0] * c
                b1 += bone_dq[j, 1] * c
                b2 += bone_dq[j, 2] * c
                b3 += bone_dq[j, 3] * c
                b4 += bone_dq[j, 4] * c
                b5 += bone_dq[j, 5] * c
                b6 += bone_dq[j, 6] * c
                b7 += bone_dq[j, 7] * c
            if not s >= zero_sum:
                return v
            # c = b / |b_r|; |b_r| >= max_k w_k > 0 (see skinning._dqs_blend)
            inv = 1.0 / np.sqrt(b0 * b0 + b1 * b1 + b2 * b2 + b3 * b3)
            qw = b0 * inv
            rx = b1 * inv
            ry = b2 * inv
            rz = b3 * inv
            dw = b4 * inv
            dx = b5 * inv
            dy = b6 * inv
            dz = b7 * inv
            # v' = v + 2 (r x (r x v + w v) + w d_vec - d_w r + r x d_vec)
            hx = qw * dx - dw * rx + (ry * dz - rz * dy)
            hy = qw * dy - dw * ry + (rz * dx - rx * dz)
            hz = qw * dz - dw * rz + (rx * dy - ry * dx)
            vx = vertices[v, 0]
            vy = vertices[v, 1]
            vz = vertices[v, 2]
            cx = ry * vz - rz * vy + qw * vx
            cy = rz * vx - rx * vz + qw * vy
            cz = rx * vy - ry * vx + qw * vz
            ox = (ry * cz - rz * cy + hx) * 2.0 + vx
            oy = (rz * cx - rx * cz + hy) * 2.0 + vy
            oz = (rx * cy - ry * cx + hz) * 2.0 + vz
            out_v[v, 0] = ox
            out_v[v, 1] = oy
            out_v[v, 2] = oz
            if not np.isfinite(ox + oy + oz):
                return v
            if with_normals:
                nx = normals[v, 0]
                ny = normals[v, 1]
                nz = normals[v, 2]
                cx = ry * nz - rz * ny + qw * nx
                cy = rz * nx - rx * nz + qw * ny
                cz = rx * ny - ry * nx + qw * nz
                ox = (ry * cz - rz * cy) * 2.0 + nx
                oy = (rz * cx - rx * cz) * 2.0 + ny
                oz = (rx * cy - ry * cx) * 2.0 + nz
                out_n[v, 0] = ox
                out_n[v, 1] = oy
                out_n[v, 2] = oz
                if not np.isfinite(ox + oy + oz):
                    return v
        return -1

    @njit(cache=True, fastmath=False, nogil=True)
    def _lbs_rows(affine, idx, w, vertices, normals, out_v, out_n, start, stop, with_normals, zero_sum, sum_atol,
                  degenerate):
        """LBS of vertices [start, stop) for one frame; returns the first vertex that fails a check, or -1.

        The checks of :func:`_dqs_rows`, but on the inputs: the sum is needed before the blend
        here (a row off 1 by more than sum_atol is divided by it), and loading the vertex early,
        before the blend, measured ~15% faster than checking the result.
        """
        n_bones = np.uint64(affine.shape[0])
        K = idx.shape[1]
        for v in range(start, stop):
            s = 0.0
            for k in range(K):
                x = w[v, k]
                if np.uint64(idx[v, k]) >= n_bones or not x >= 0.0:
                    return v
                s += x
            if not (s >= zero_sum and np.isfinite(s)):
                return v
            x = vertices[v, 0]
            y = vertices[v, 1]
            z = vertices[v, 2]
            if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
                return v
            renormalise = abs(s - 1.0) > sum_atol
            inv_s = 1.0 / s
            a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = a8 = a9 = a10 = a11 = 0.0
            for k in range(K):
                j = idx[v, k]
                c = w[v, k] * inv_s if renormalise else w[v, k]
                a0 += affine[j, 0] * c
                a1 += affine[j, 1] * c
                a2 += affine[j, 2] * c
                a3 += affine[j, 3] * c
                a4 += affine[j, 4] * c
                a5 += affine[j, 5] * c
                a6 += affine[j, 6] * c
                a7 += affine[j, 7] * c
                a8 += affine[j, 8] * c
                a9 += affine[j, 9] * c
                a10 += affine[j, 10] * c
                a11 += affine[j, 11] * c
            out_v[v, 0] = a0 * x + a1 * y + a2 * z + a3
            out_v[v, 1] = a4 * x + a5 * y + a6 * z + a7
            out_v[v, 2] = a8 * x + a9 * y + a10 * z + a11
            if with_normals:
                x = normals[v, 0]
                y = normals[v, 1]
                z = normals[v, 2]
                if not np.isfinite(x + y + z):  # the result below is finite (zero) for inf
                    return v
                # A^-T = cof(A) / det(A): rows a1 x a2, a2 x a0, a0 x a1 of the rows a_i of A;
                # only the direction and the sign of det matter after renormalising
                c00 = a5 * a10 - a6 * a9
                c01 = a6 * a8 - a4 * a10
                c02 = a4 * a9 - a5 * a8
                c10 = a9 * a2 - a10 * a1
                c11 = a10 * a0 - a8 * a2
                c12 = a8 * a1 - a9 * a0
                c20 = a1 * a6 - a2 * a5
                c21 = a2 * a4 - a0 * a6
                c22 = a0 * a5 - a1 * a4
                det = a0 * c00 + a1 * c01 + a2 * c02
                m0 = c00 * x + c01 * y + c02 * z
                m1 = c10 * x + c11 * y + c12 * z
                m2 = c20 * x + c21 * y + c22 * z
                length = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
                n_len = np.sqrt(x * x + y * y + z * z)
                scale = n_len / length if length > degenerate * n_len else 0.0
                if det < 0.0:
                    scale = -scale
                out_n[v, 0] = m0 * scale
                out_n[v, 1] = m1 * scale
                out_n[v, 2] = m2 * scale
        return -1

    @njit(cache=True, fastmath=False, nogil=True)
    def _one_hemisphere(sign):
        """(F, B, B) -> (F,) bool: no negative entry in the frame's table."""
        out = np.ones(sign.shape[0], dtype=np.bool_)
        for f in range(sign.shape[0]):
            for a in range(sign.shape[1]):
                for b in range(sign.shape[2]):
                    if sign[f, a, b] < 0.0:
                        out[f] = False
        return out

    @njit(cache=True, fastmath=False, nogil=True)
    def _dqs_serial(bone_dq, sign, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum):
        one = _one_hemisphere(sign)
        for f in range(bone_dq.shape[0]):
            bad = _dqs_rows(bone_dq[f], sign[f], one[f], idx, w, vertices, normals, out_v[f], out_n[f], 0,
                            vertices.shape[0], with_normals, zero_sum)
            if bad >= 0:
                return bad
        return -1

    @njit(cache=True, fastmath=False, nogil=True, parallel=True)
    def _dqs_parallel(bone_dq, sign, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum, chunk):
        one = _one_hemisphere(sign)
        V = vertices.shape[0]
        n_chunks = (V + chunk - 1) // chunk
        n_jobs = bone_dq.shape[0] * n_chunks
        bad = np.empty(n_jobs, dtype=np.int64)
        for job in prange(n_jobs):
            f = job // n_chunks
            start = (job - f * n_chunks) * chunk
            bad[job] = _dqs_rows(bone_dq[f], sign[f], one[f], idx, w, vertices, normals, out_v[f], out_n[f], start,
                                 min(start + chunk, V), with_normals, zero_sum)
        return bad.max()

    @njit(cache=True, fastmath=False, nogil=True)
    def _lbs_serial(affine, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum, sum_atol, degenerate):
        for f in range(affine.shape[0]):
            bad = _lbs_rows(affine[f], idx, w, vertices, normals, out_v[f], out_n[f], 0, vertices.shape[0],
                            with_normals, zero_sum, sum_atol, degenerate)
            if bad >= 0:
                return bad
        return -1

    @njit(cache=True, fastmath=False, nogil=True, parallel=True)
    def _lbs_parallel(affine, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum, sum_atol, degenerate,
                      chunk):
        V = vertices.shape[0]
        n_chunks = (V + chunk - 1) // chunk
        n_jobs = affine.shape[0] * n_chunks
        bad = np.empty(n_jobs, dtype=np.int64)
        for job in prange(n_jobs):
            f = job // n_chunks
            start = (job - f * n_chunks) * chunk
            bad[job] = _lbs_rows(affine[f], idx, w, vertices, normals, out_v[f], out_n[f], start,
                                 min(start + chunk, V), with_normals, zero_sum, sum_atol, degenerate)
        return bad.max()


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
    if HAVE_NUMBA:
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
        How far from rigid a matrix may be (kinematics.quat.ORTHONORMAL_ATOL).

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
    if not HAVE_NUMBA:
        from kinematics.dualquat import dq_from_rt_impl
        from kinematics.quat import quat_from_matrix_impl

        from skin_preview.skinning import skinning_transforms

        R, t = skinning_transforms(rest, posed)
        bone_dq = dq_from_rt_impl(quat_from_matrix_impl(R), t)
        return bone_dq, hemisphere_signs(bone_dq)
    bone_dq, sign = np.empty((F, B, 8)), np.empty((F, B, B))
    if not _prep_dq(_frozen(rest), _frozen(posed), float(atol), bone_dq, sign):
        raise InvalidInput("rest or posed: not finite rigid transforms")
    return bone_dq, sign


def bone_affines(rest, posed, atol: float) -> np.ndarray:
    """The skinning transforms ``S_j = M~_j M_j^-1`` as row-major ``[R | t]``: (F, B, 12) float64.

    Parameters and errors as for :func:`bone_dualquats`.
    """
    rest, posed = _as_frames(rest, posed)
    F, B = posed.shape[:2]
    if not HAVE_NUMBA:
        from skin_preview.skinning import skinning_transforms

        R, t = skinning_transforms(rest, posed)
        return np.concatenate([R, t[..., None]], axis=-1).reshape(F, B, 12)
    affine = np.empty((F, B, 12))
    if not _prep_affine(_frozen(rest), _frozen(posed), float(atol), affine):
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
    if not HAVE_NUMBA:
        return _numpy_frames("dqs", bone_dq, idx, w, vertices, normals)
    with_normals = normals is not None
    (idx, w, vertices, normals), out_v, out_n = _prepare(idx, w, vertices, normals, F)
    bone_dq, sign, zero_sum = _frozen(bone_dq), _frozen(sign), float(zero_sum)
    args = (bone_dq, sign, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum)
    one = _one_hemisphere(sign)
    frames = [(bone_dq[f], sign[f], one[f], out_v[f], out_n[f]) for f in range(F)]

    def rows(f: int, start: int, stop: int) -> int:
        dq_f, sign_f, one_f, out_v_f, out_n_f = frames[f]
        return _dqs_rows(dq_f, sign_f, one_f, idx, w, vertices, normals, out_v_f, out_n_f, start, stop, with_normals,
                         zero_sum)

    bad = _run(_dqs_serial, rows, _dqs_parallel, args, vertices.shape[0], F, n_threads, scheduler)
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
        skinning.DEGENERATE_NORMAL: normals go by the cofactor (inverse transpose) of the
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
    if not HAVE_NUMBA:
        return _numpy_frames("lbs", affine, idx, w, vertices, normals, sum_atol)
    with_normals = normals is not None
    (idx, w, vertices, normals), out_v, out_n = _prepare(idx, w, vertices, normals, F)
    affine, tail = _frozen(affine), (with_normals, float(zero_sum), float(sum_atol), float(degenerate))
    args = (affine, idx, w, vertices, normals, out_v, out_n, *tail)
    frames = [(affine[f], out_v[f], out_n[f]) for f in range(F)]

    def rows(f: int, start: int, stop: int) -> int:
        affine_f, out_v_f, out_n_f = frames[f]
        return _lbs_rows(affine_f, idx, w, vertices, normals, out_v_f, out_n_f, start, stop, *tail)

    bad = _run(_lbs_serial, rows, _lbs_parallel, args, vertices.shape[0], F, n_threads, scheduler)
    if bad >= 0:
        raise InvalidInput(f"vertex {bad}: an index, weight, position or normal failed the checks")
    return out_v, (out_n if with_normals else None)


def _numpy_frames(method: str, per_bone: np.ndarray, idx, w, vertices, normals, sum_atol: float = 1e-12):
    """skin_preview.skinning's numpy route, frame by frame (imported here: skinning imports this module)."""
    from skin_preview.skinning import _skin_frame_blended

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
        _skin_frame_blended(method, per_bone[f], vertices, normals, idx, w, out_v[f],
                            None if out_n is None else out_n[f])
    return out_v, out_n
