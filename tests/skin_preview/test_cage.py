"""Mean-value coordinates and cage deformation (skin_preview.cage), against the paper's other formulations."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from skin_preview.cage import (
    blend_with_skin,
    cage_deform,
    mean_value_coordinates,
    negative_coordinates,
)


def cube():
    box = trimesh.creation.box(extents=(2, 2, 2))
    return np.asarray(box.vertices, dtype=float), np.asarray(box.faces, dtype=np.int64)


def dented_cube(depth=-0.8):
    """The cube [-1, 1]^3 with its top face a fan of four triangles around a centre pushed down to z = depth."""
    v, f = cube()
    top = v[:, 2] > 0
    keep = [i for i, tri in enumerate(f) if not np.all(top[tri])]
    corners = np.flatnonzero(top)
    angle = np.arctan2(v[corners, 1], v[corners, 0])
    ring = corners[np.argsort(angle)]  # counter-clockwise seen from above
    centre = len(v)
    fan = [[ring[i], ring[(i + 1) % 4], centre] for i in range(4)]
    return np.concatenate([v, [[0, 0, depth]]]), np.concatenate([f[keep], fan])


def mean_vector_coordinates(x, p, f):
    """The paper's first formulation: per face, the mean vector m of the spherical triangle,
    m = sum_i theta_i / 2 n_i (n_i = u_(i+1) x u_(i+2) normalised: signed by the face's winding), split along the vertex directions, m = sum_i beta_i u_i, w_i = beta_i / d_i."""
    w = np.zeros(len(p))
    for tri in f:
        rel = p[tri] - x
        d = np.linalg.norm(rel, axis=1)
        u = rel / d[:, None]
        m = np.zeros(3)
        for i in range(3):
            a, b = u[(i + 1) % 3], u[(i + 2) % 3]
            n = np.cross(a, b)
            m += np.arccos(np.clip(a @ b, -1, 1)) / 2 * n / np.linalg.norm(n)
        w[tri] += np.linalg.solve(u.T, m) / d
    return w / w.sum()


def sphere_integral_coordinates(x, p, f, n_dirs=200_000):
    """The definition, by brute force: w_i = integral over directions of (hat function i at the hit point) / r."""
    k = np.arange(n_dirs) + 0.5
    z = 1 - 2 * k / n_dirs
    a = np.pi * (1 + 5 ** 0.5) * k
    dirs = np.stack([np.sqrt(1 - z * z) * np.cos(a), np.sqrt(1 - z * z) * np.sin(a), z], axis=1)
    w = np.zeros(len(p))
    for tri in f:
        v0, e1, e2 = p[tri[0]], p[tri[1]] - p[tri[0]], p[tri[2]] - p[tri[0]]
        A = np.stack([np.broadcast_to(e1, dirs.shape), np.broadcast_to(e2, dirs.shape), -dirs], axis=-1)
        b1, b2, r = np.linalg.solve(A, np.broadcast_to(x - v0, dirs.shape)[..., None])[..., 0].T
        hit = (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1) & (r > 0)
        w[tri] += (np.stack([1 - b1 - b2, b1, b2])[:, hit] / r[hit]).sum(axis=1)
    return w / w.sum()


@pytest.fixture(scope="module")
def inside():
    return np.random.default_rng(5).uniform(-0.95, 0.95, (400, 3))


def test_against_the_mean_vector_formulation(inside):
    for p, f in (cube(), dented_cube()):
        pts = inside[inside[:, 2] < -0.82] if len(p) == 9 else inside
        phi = mean_value_coordinates(pts[:40], p, f)
        want = np.array([mean_vector_coordinates(x, p, f) for x in pts[:40]])
        np.testing.assert_allclose(phi, want, atol=1e-10)


def test_against_numerical_integration_over_the_sphere():
    p, f = cube()
    x = np.array([0.3, -0.5, 0.2])
    np.testing.assert_allclose(mean_value_coordinates(x[None], p, f)[0], sphere_integral_coordinates(x, p, f),
                               atol=2e-3)


def test_partition_of_unity_and_linear_precision(inside):
    for p, f in (cube(), dented_cube()):
        phi = mean_value_coordinates(inside, p, f)
        np.testing.assert_allclose(phi.sum(axis=1), 1, atol=1e-12)
        np.testing.assert_allclose(phi @ p, inside, atol=1e-12)


def test_an_affine_cage_motion_moves_every_point_by_it(inside):
    p, f = dented_cube()
    A = np.array([[1.2, 0.3, -0.1], [0.0, 0.8, 0.4], [0.2, -0.3, 1.5]])
    t = np.array([0.5, -2.0, 0.25])
    phi = mean_value_coordinates(inside, p, f)
    np.testing.assert_allclose(cage_deform(p, p @ A.T + t, phi), inside @ A.T + t, atol=1e-12)


def test_points_on_the_cage_are_reproduced():
    p, f = cube()
    on_face = np.array([[0.2, -0.4, 1.0], [1.0, 0.1, 0.3], [-0.5, -1.0, -0.2]])
    on_edge = np.array([[1.0, 1.0, 0.3]])
    pts = np.concatenate([p, on_face, on_edge])
    phi = mean_value_coordinates(pts, p, f)
    np.testing.assert_allclose(phi[:8], np.eye(8), atol=0)
    np.testing.assert_allclose(phi @ p, pts, atol=1e-12)
    assert np.all(phi >= -1e-12)
    posed = p + np.random.default_rng(1).normal(0, 0.1, p.shape)
    np.testing.assert_allclose(cage_deform(p, posed, phi)[:8], posed, atol=0)


def test_positive_inside_a_convex_cage(inside):
    hull = trimesh.convex.convex_hull(np.random.default_rng(2).normal(size=(30, 3)) * 2)
    side = np.einsum("fi,nfi->nf", hull.face_normals, inside[:, None] - hull.triangles[:, 0])
    pts = inside[np.all(side < 0, axis=1)]
    assert len(pts) > 50
    phi = mean_value_coordinates(pts, hull.vertices, hull.faces)
    assert phi.min() > 0
    assert len(negative_coordinates(phi)[0]) == 0
    assert mean_value_coordinates(inside, *cube()).min() > 0


def test_negative_coordinates_inside_a_non_convex_cage_are_found():
    p, f = dented_cube(depth=-0.9)
    pts = np.array([[0.0, 0.0, -0.95], [0.9, 0.9, 0.9], [0.7, 0.0, 0.5]])
    phi = mean_value_coordinates(pts, p, f)
    rows, worst = negative_coordinates(phi)
    assert len(rows) > 0 and np.all(worst < 0)
    np.testing.assert_allclose(worst, phi[rows].min(axis=1))
    assert np.all(np.diff(worst) >= 0)  # worst first


def test_smooth_across_the_plane_of_a_cage_face_inside():
    """The dent's faces' planes cut through the cage; a point crossing one sees no jump."""
    p, f = dented_cube()
    tri = p[f[-1]]
    n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
    n /= np.linalg.norm(n)
    # A point inside the cube, in the plane of the last fan triangle beyond its dent tip (not on it).
    base = tri[2] + 0.08 * (tri[2] - (tri[0] + tri[1]) / 2)
    assert np.all(np.abs(base) < 1) and abs((base - tri[0]) @ n) < 1e-12
    offsets = np.linspace(-1e-6, 1e-6, 21)
    phi = mean_value_coordinates(base + offsets[:, None] * n, p, f)
    assert np.abs(np.diff(phi, axis=0)).max() < 1e-6
    far = mean_value_coordinates(base + np.array([[-1e-3], [1e-3]]) * n, p, f)
    np.testing.assert_allclose(phi[10], far.mean(axis=0), atol=1e-5)


def test_blend_with_skin_and_bad_input():
    skinned, caged = np.zeros((3, 3)), np.ones((3, 3))
    np.testing.assert_allclose(blend_with_skin(skinned, caged, [0, 0.25, 1]), [[0] * 3, [0.25] * 3, [1] * 3])
    with pytest.raises(ValueError, match="mask"):
        blend_with_skin(skinned, caged, [0, 2, 1])
    p, f = cube()
    with pytest.raises(ValueError, match="not closed"):
        mean_value_coordinates(np.zeros((1, 3)), p, f[:-1])
    with pytest.raises(ValueError, match="posed_cage"):
        cage_deform(p, p[:-1], np.zeros((1, 8)))
