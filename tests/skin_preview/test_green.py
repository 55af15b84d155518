"""Green coordinates (skin_preview.green) against quadrature of their defining integrals."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skin_preview.green import green_coordinates, green_deform

from .test_cage import cube, dented_cube


def quadrature(x, p, f, level=6):
    """phi_i = integral of hat_i dG/dn, psi_j = -integral of G over face j, G = -1 / (4 pi r): midpoints of
    4**level sub-triangles per face."""
    m = 2 ** level
    i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    up, down = i + j < m, i + j < m - 1
    b1 = np.concatenate([(i[up] + 1 / 3) / m, (i[down] + 2 / 3) / m])
    b2 = np.concatenate([(j[up] + 1 / 3) / m, (j[down] + 2 / 3) / m])
    phi, psi = np.zeros(len(p)), np.zeros(len(f))
    for g, (a, b, c) in enumerate(p[f]):
        cross = np.cross(b - a, c - a)
        area, normal = np.linalg.norm(cross) / 2, cross / np.linalg.norm(cross)
        r = a + b1[:, None] * (b - a) + b2[:, None] * (c - a) - x
        d = np.linalg.norm(r, axis=1)
        dA = area / len(b1)
        psi[g] = (dA / (4 * np.pi * d)).sum()
        dG = r @ normal / (4 * np.pi * d ** 3)
        phi[f[g]] += np.stack([1 - b1 - b2, b1, b2]) @ dG * dA
    return phi, psi


def normals(p, f):
    n = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


@pytest.mark.parametrize("x", [[0.3, -0.5, 0.2], [0.0, 0.0, 0.0], [-0.6, 0.7, -0.4]])
def test_against_quadrature_of_the_integrals(x):
    p, f = cube()
    phi, psi = green_coordinates(np.array([x]), p, f)
    want_phi, want_psi = quadrature(np.array(x), p, f)
    np.testing.assert_allclose(phi[0], want_phi, atol=1e-4)
    np.testing.assert_allclose(psi[0], want_psi, atol=1e-4)


def test_reproduction_unity_and_positive_psi():
    rng = np.random.default_rng(7)
    for p, f in (cube(), dented_cube()):
        x = rng.uniform(-0.9, 0.9, (200, 3))
        x = x[x[:, 2] < -0.85] if len(p) == 9 else x
        phi, psi = green_coordinates(x, p, f)
        np.testing.assert_allclose(phi @ p + psi @ normals(p, f), x, atol=1e-11)
        np.testing.assert_allclose(phi.sum(axis=1), 1, atol=1e-11)
        assert psi.min() > 0


def test_a_similarity_of_the_cage_moves_the_points_by_it():
    p, f = dented_cube()
    x = np.random.default_rng(8).uniform(-0.9, 0.9, (50, 3))
    x[:, 2] = np.minimum(x[:, 2], -0.85)
    phi, psi = green_coordinates(x, p, f)
    a = math.radians(40)
    R = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    k, t = 1.7, np.array([0.2, -1.0, 3.0])
    np.testing.assert_allclose(green_deform(p, f, k * p @ R.T + t, phi, psi), k * x @ R.T + t, atol=1e-11)
    with pytest.raises(ValueError, match="posed_cage"):
        green_deform(p, f, p[:-1], phi, psi)
