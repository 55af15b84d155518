"""The numba-compiled skinning loops: DQS and LBS in one pass per vertex, over ``(V, 3)`` / ``(V, K)`` float64.

Data form
---------
- ``vertices (V, 3)``, ``normals (V, 3)`` float64 (``(0, 3)`` for none), ``idx (V, K)`` intp,
  ``w (V, K)`` float64: the shell and its influences, read-only C-contiguous.
- per frame and bone, the skinning transform ``S_j = M~_j M_j^-1`` as ``bone_dq (B, 8)`` with its
  hemisphere table ``sign (B, B)``, or as ``affine (B, 12)`` row-major ``[R | t]`` entries; the
  ``*_serial`` / ``*_parallel`` loops take them for F frames, ``(F, B, 8)``, ``(F, B, B)``, ``(F, B, 12)``.
- outputs ``out_v``, ``out_n`` ``(V, 3)`` per frame (``(F, V, 3)`` for F), written in place.
- a loop returns the first vertex that failed a check, or -1.

What they compute is :mod:`skin_preview.blend`, per vertex instead of per block (Kavan, Collins,
Zara, O'Sullivan, "Geometric Skinning with Approximate Dual Quaternion Blending", ACM TOG 27(4),
2008, Algorithm 1, for DQS): the same operations in the same order with ``fastmath=False`` (no
reassociation, no fused multiply-adds), so the two routes agree to rounding (the tests hold them
to 1e-12). One pass over the shell, ~112 bytes of memory traffic per vertex and no temporaries,
where the numpy route makes ~20 passes.

The loops also check what the numpy route checks, in the same pass: indices in ``[0, B)``,
weights finite and >= 0 with a row sum >= ``zero_sum``, vertices and normals finite; and
:func:`prep_dq` / :func:`prep_affine` check the matrices (finite, bottom row ``[0, 0, 0, 1]`` and
orthonormal within ``atol``, det > 0).

Weights: LBS divides a row by its sum where that is off 1 by more than ``sum_atol``, as the
numpy route does. DQS never needs to: ``c = b / |b_r|`` is the same for any positive multiple
of a row's weights.

Importing this module imports numba (and raises ImportError without it); only
:mod:`skin_preview.kernels` imports it, on first use, which also spreads the work over threads.

Compilation
-----------
``@njit(cache=True)``: the first call of each loop compiles it and stores the machine code in
``__pycache__`` beside this file. On this 2-core machine all that skin() needs takes ~8 s
(DQS ~4.3 s with the bone preparation and ~1 s more for the pool's entry point, LBS ~1.6 s
and ~0.9 s); the prange loops, compiled only when asked for, ~4 s and ~2.6 s more. Later
processes load them from there: ~0.5 s at the first call, then nothing. Inputs are passed as
read-only C-contiguous views, so writable and read-only arrays share one compiled signature.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

__all__ = [
    "dqs_parallel",
    "dqs_rows",
    "dqs_serial",
    "lbs_parallel",
    "lbs_rows",
    "lbs_serial",
    "one_hemisphere",
    "prep_affine",
    "prep_dq",
]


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
def prep_dq(rest, posed, atol, dq, sign):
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
            # kinematics.rotation_matrix.quat_from_matrix_impl: K = 4 q q^T (Markley 2008, Shepperd 1978);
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
def prep_affine(rest, posed, atol, affine):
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
def dqs_rows(bone_dq, sign, one_hemisphere, idx, w, vertices, normals, out_v, out_n, start, stop, with_normals,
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
        # c = b / |b_r|; |b_r| >= max_k w_k > 0 (see blend.dqs_blend)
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
def lbs_rows(affine, idx, w, vertices, normals, out_v, out_n, start, stop, with_normals, zero_sum, sum_atol,
              degenerate):
    """LBS of vertices [start, stop) for one frame; returns the first vertex that fails a check, or -1.

    The checks of :func:`dqs_rows`, but on the inputs: the sum is needed before the blend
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
def one_hemisphere(sign):
    """(F, B, B) -> (F,) bool: no negative entry in the frame's table."""
    out = np.ones(sign.shape[0], dtype=np.bool_)
    for f in range(sign.shape[0]):
        for a in range(sign.shape[1]):
            for b in range(sign.shape[2]):
                if sign[f, a, b] < 0.0:
                    out[f] = False
    return out

@njit(cache=True, fastmath=False, nogil=True)
def dqs_serial(bone_dq, sign, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum):
    one = one_hemisphere(sign)
    for f in range(bone_dq.shape[0]):
        bad = dqs_rows(bone_dq[f], sign[f], one[f], idx, w, vertices, normals, out_v[f], out_n[f], 0,
                        vertices.shape[0], with_normals, zero_sum)
        if bad >= 0:
            return bad
    return -1

@njit(cache=True, fastmath=False, nogil=True, parallel=True)
def dqs_parallel(bone_dq, sign, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum, chunk):
    one = one_hemisphere(sign)
    V = vertices.shape[0]
    n_chunks = (V + chunk - 1) // chunk
    n_jobs = bone_dq.shape[0] * n_chunks
    bad = np.empty(n_jobs, dtype=np.int64)
    for job in prange(n_jobs):
        f = job // n_chunks
        start = (job - f * n_chunks) * chunk
        bad[job] = dqs_rows(bone_dq[f], sign[f], one[f], idx, w, vertices, normals, out_v[f], out_n[f], start,
                             min(start + chunk, V), with_normals, zero_sum)
    return bad.max()

@njit(cache=True, fastmath=False, nogil=True)
def lbs_serial(affine, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum, sum_atol, degenerate):
    for f in range(affine.shape[0]):
        bad = lbs_rows(affine[f], idx, w, vertices, normals, out_v[f], out_n[f], 0, vertices.shape[0],
                        with_normals, zero_sum, sum_atol, degenerate)
        if bad >= 0:
            return bad
    return -1

@njit(cache=True, fastmath=False, nogil=True, parallel=True)
def lbs_parallel(affine, idx, w, vertices, normals, out_v, out_n, with_normals, zero_sum, sum_atol, degenerate,
                  chunk):
    V = vertices.shape[0]
    n_chunks = (V + chunk - 1) // chunk
    n_jobs = affine.shape[0] * n_chunks
    bad = np.empty(n_jobs, dtype=np.int64)
    for job in prange(n_jobs):
        f = job // n_chunks
        start = (job - f * n_chunks) * chunk
        bad[job] = lbs_rows(affine[f], idx, w, vertices, normals, out_v[f], out_n[f], start,
                             min(start + chunk, V), with_normals, zero_sum, sum_atol, degenerate)
    return bad.max()
