"""Green coordinates of points in a closed triangle cage (Lipman, Levin & Cohen-Or 2008): shape-preserving cages.

Data form
---------
In: ``points (N, 3)`` float64 inside the cage; ``cage_vertices (C, 3)`` float64 and ``cage_faces (G, 3)``
int64, closed and wound counter-clockwise seen from outside (outward normals). Out: ``phi (N, C)`` and
``psi (N, G)`` float64. A posed cage ``(C, 3)`` moves a point to
``phi @ posed + psi @ (s * n')`` (:func:`green_deform`): ``n'`` the posed faces' unit outward normals and
``s`` each face's stretch factor (the paper's eq. 8), so a face scaled by k contributes a k-fold normal.

The coordinates
---------------
From Green's third identity for a harmonic f inside the cage, with G(x, y) = -1 / (4 pi |x - y|):
``phi_i(y) = integral over the faces around vertex i of hat_i(x) dG/dn(x, y)`` and
``psi_j(y) = -integral over face j of G(x, y)`` (so psi >= 0). Computed in closed form per face by the
paper's Algorithm 1 (its GCTriInt) on each point's projection onto the face plane. What they promise:
``phi @ cage + psi @ n == points`` (linear reproduction), and under a similarity of the cage (rotation,
uniform scale, shift) the points move by that similarity exactly, which is the conformal, shape-preserving
behaviour MVC lacks. ``sum(phi) == 1`` inside (the solid angle of the whole cage is 4 pi). phi may be
negative, and the map is not affine-invariant (a shear of the cage does not shear the points).
"""

from __future__ import annotations

import numpy as np

from skin_preview.cage import _check

__all__ = ["GREEN_EPS", "green_coordinates", "green_deform"]

#: Below this a length, a sine or a weight vector counts as zero (a point on a face's plane or edge line).
GREEN_EPS = 1e-12
#: Points per block: temporaries are ~40 arrays of (block, G, 3) float64.
GREEN_BLOCK_POINTS = 1024


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _unit(a):
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    return a / np.where(n > GREEN_EPS, n, 1.0)


def _angle(a, b):
    """The angle between vectors a and b (robust near 0 and pi: atan2 of |a x b| and a . b)."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), _dot(a, b))


def _tri_int(p, v1, v2, eta):
    """GCTriInt: (-1 / 4 pi) times the integral of 1 / |x - eta| over the triangle (p, v1, v2) (eta above p)."""
    alpha = _angle(v2 - v1, p - v1)
    beta = _angle(v1 - p, v2 - p)
    lam = _dot(p - v1, p - v1) * np.sin(alpha) ** 2
    c = _dot(p - eta, p - eta)
    sqrt_c, sqrt_lam = np.sqrt(c), np.sqrt(lam)
    out = []
    for theta in (np.pi - alpha, np.pi - alpha - beta):
        S, C = np.sin(theta), np.cos(theta)
        with np.errstate(divide="ignore", invalid="ignore"):
            first = 2.0 * sqrt_c * np.arctan(sqrt_c * C / np.sqrt(lam + S * S * c))
            inner = (2.0 * sqrt_lam * S * S / (1.0 - C) ** 2) * (
                1.0 - 2.0 * c * C / (c * (1.0 + C) + lam + np.sqrt(lam * lam + lam * c * S * S)))
            second = np.where(sqrt_lam * S * S > 0.0, sqrt_lam * np.log(inner), 0.0)
        out.append(-np.sign(S) / 2.0 * (np.where(np.isfinite(first), first, 0.0) + second))
    value = -np.abs(out[0] - out[1] - sqrt_c * beta) / (4.0 * np.pi)  # the paper's erratum: - sqrt(c) beta
    return np.where(np.isfinite(value), value, 0.0)


def _block(x, p, f, normals):
    """(n, C) phi and (n, G) psi for a block of points."""
    n, C = len(x), len(p)
    v = p[None, f, :] - x[:, None, None, :]  # (n, G, 3, 3): the face's corners relative to the point
    nrm = np.broadcast_to(normals[None, :, :], (n, len(f), 3))
    proj = _dot(v[:, :, 0], nrm)[..., None] * nrm  # the point's foot on the face plane, relative to the point
    zero = np.zeros_like(proj)
    nxt = [1, 2, 0]
    s, I, II, N = [], [], [], []
    for l in range(3):
        a, b = v[:, :, l], v[:, :, nxt[l]]
        s.append(np.sign(_dot(np.cross(a - proj, b - proj), nrm)))
        I.append(_tri_int(proj, a, b, zero))
        II.append(_tri_int(zero, b, a, zero))
        N.append(_unit(np.cross(b, a)))
    total = -np.abs(s[0] * I[0] + s[1] * I[1] + s[2] * I[2])
    psi = -total
    w = nrm * total[..., None] + sum(N[k] * II[k][..., None] for k in range(3))
    live = np.linalg.norm(w, axis=-1) > GREEN_EPS
    phi = np.zeros((n, C))
    for l in range(3):
        with np.errstate(divide="ignore", invalid="ignore"):
            share = _dot(N[nxt[l]], w) / _dot(N[nxt[l]], v[:, :, l])
        share = np.where(live & np.isfinite(share), share, 0.0)
        phi += share @ _one_hot(f[:, l], C)
    return phi, psi


def _one_hot(index, size):
    out = np.zeros((len(index), size))
    out[np.arange(len(index)), index] = 1.0
    return out


def _face_normals(p, f):
    return _unit(np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]))


def green_coordinates(points, cage_vertices, cage_faces) -> tuple[np.ndarray, np.ndarray]:
    """``(phi (N, C), psi (N, G))``: Green coordinates of points inside a closed, outward-wound cage.

    Raises
    ------
    ValueError
        On wrong shapes, non-finite values, or a cage that is not closed.
    """
    x, p, f = _check(points, cage_vertices, cage_faces)
    normals = _face_normals(p, f)
    phi = np.empty((len(x), len(p)))
    psi = np.empty((len(x), len(f)))
    for start in range(0, len(x), GREEN_BLOCK_POINTS):
        rows = slice(start, start + GREEN_BLOCK_POINTS)
        phi[rows], psi[rows] = _block(x[rows], p, f, normals)
    return phi, psi


def green_deform(rest_cage, cage_faces, posed_cage, phi, psi) -> np.ndarray:
    """``(N, 3)``: points moved by a posed cage, ``phi @ posed + psi @ (s_j n'_j)``.

    ``s_j`` is the paper's stretch factor of face j, ``sqrt(|u'|^2 |v|^2 - 2 (u' . v')(u . v) + |v'|^2 |u|^2) /
    (sqrt(8) area_j)`` with u, v the rest face's first two edges and u', v' the posed ones: 1 for a rigid
    motion, k for a uniform scale by k.
    """
    p = np.asarray(rest_cage, dtype=np.float64)
    q = np.asarray(posed_cage, dtype=np.float64)
    f = np.asarray(cage_faces, dtype=np.int64)
    if q.shape != p.shape or np.shape(phi)[1:] != (len(p),) or np.shape(psi)[1:] != (len(f),):
        raise ValueError(f"posed_cage {q.shape}, phi {np.shape(phi)}, psi {np.shape(psi)}: expected ({len(p)}, 3), "
                         f"(N, {len(p)}) and (N, {len(f)})")
    u, v = p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]
    u2, v2 = q[f[:, 1]] - q[f[:, 0]], q[f[:, 2]] - q[f[:, 0]]
    area = 0.5 * np.linalg.norm(np.cross(u, v), axis=1)
    s = np.sqrt(_dot(u2, u2) * _dot(v, v) - 2.0 * _dot(u2, v2) * _dot(u, v) + _dot(v2, v2) * _dot(u, u)) / (
        np.sqrt(8.0) * area)
    return np.asarray(phi) @ q + np.asarray(psi) @ (s[:, None] * _face_normals(q, f))
