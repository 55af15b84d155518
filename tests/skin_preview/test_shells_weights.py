"""Tests for skin_preview.meshes (tube, load_mesh) and skin_preview.weights."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

import skin_preview.weights as weights_mod
from kinematics import load_rig, rig_from_dict
from skin_preview import blend_weights, load_mesh, load_weights, nearest_weights, save_weights, tube
from skin_preview.weights import bone_distances

from ..kinematics.rigs import CONFIGS, servo

RIGS = ("arm3", "head", "hero")


def example(name):
    return load_rig(CONFIGS / "rigs" / f"{name}.yaml")


def straight_rig(lengths=(0.2, 0.15), origin=(0.1, -0.2, 0.3)):
    bones = [{"name": "b0", "length": lengths[0], "origin": list(origin), "tangent": [0, 0.6, 0.8],
              "normal": [1, 0, 0]}]
    for i, length in enumerate(lengths[1:], start=1):
        bones.append({"name": f"b{i}", "parent": f"b{i - 1}", "length": length,
                      "joint": {"name": f"j{i}", "axis": "binormal", "range_deg": [-90, 90],
                                "max_speed_dps": 90, "max_accel_dps2": 500, "servo": servo(i)}})
    return rig_from_dict({"name": "straight", "bones": bones})


def segment_distances(points, rig):
    """Brute force, (V, B, 3) at once: distance to the closest point of each rest-pose bone."""
    rest = rig.rest()
    o, d = rest[:, :3, 3], rest[:, :3, 0]
    length = np.array([b.length for b in rig.bones])
    s = np.clip(np.einsum("vbi,bi->vb", points[:, None] - o, d), 0, length)
    return np.linalg.norm(points[:, None] - (o + s[..., None] * d), axis=-1)


def enclosed_volume(vertices, faces):
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return np.einsum("fi,fi->f", a, np.cross(b, c)).sum() / 6.0


def assert_closed_manifold(faces):
    """Every undirected edge in exactly two faces, once in each direction (consistent winding)."""
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    counts = Counter(map(tuple, np.sort(directed, axis=1)))
    assert set(counts.values()) == {2}
    assert len(set(map(tuple, directed))) == len(directed)
    assert np.all(faces[:, 0] != faces[:, 1]) and np.all(faces[:, 1] != faces[:, 2]) and np.all(faces[:, 0] != faces[:, 2])


# --------------------------------------------------------------------------- tube


@pytest.mark.parametrize("name", RIGS)
def test_tube_is_watertight_with_outward_unit_normals(name):
    rig = example(name)
    v, f, n = tube(rig, radius=0.015)
    assert v.dtype == np.float64 and f.dtype == np.int64 and n.shape == v.shape
    assert f.min() == 0 and f.max() == len(v) - 1
    assert_closed_manifold(f)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert enclosed_volume(v, f) > 0  # counter-clockwise from outside
    # Face normals agree with the vertex normals of their corners.
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    assert np.all(np.einsum("fi,fi->f", fn, n[f].sum(axis=1)) > 0)
    # Every vertex is inside or on the sleeve: within the radius of some bone.
    assert np.max(segment_distances(v, rig).min(axis=1)) <= 0.015 * (1 + 1e-9)


@pytest.mark.parametrize("rig_fn", [lambda: example("arm3"), straight_rig])
def test_tube_of_a_straight_chain_lies_at_the_radius(rig_fn):
    rig = rig_fn()
    r = 0.025
    v, f, n = tube(rig, radius=r, ring_segments=12, rings_per_bone=5, cap_rings=3)
    d = segment_distances(v, rig).min(axis=1)
    np.testing.assert_allclose(d, r, rtol=1e-12)
    n_bones = sum(b.length > 0 for b in rig.bones)
    rings = n_bones * 5 + 1 + 2 * 3
    assert len(v) == 12 * rings + 2 and len(f) == 2 * 12 * rings  # one capsule
    # Normals point away from the bones, along the closest-point direction.
    rest = rig.rest()
    o, dirs = rest[:, :3, 3], rest[:, :3, 0]
    lengths = np.array([b.length for b in rig.bones])
    start, end = o[0], o[-1] + lengths[-1] * dirs[-1]
    axis = (end - start) / np.linalg.norm(end - start)
    s = np.clip((v - start) @ axis, 0, np.linalg.norm(end - start))
    np.testing.assert_allclose(n, (v - (start + s[:, None] * axis)) / r, atol=1e-12)
    # Volume near the capsule's, pi r^2 L + 4/3 pi r^3, less the inscribed polygon's shortfall.
    L = np.linalg.norm(end - start)
    assert enclosed_volume(v, f) == pytest.approx(math.pi * r * r * L + 4 / 3 * math.pi * r**3, rel=0.1)
    v64, f64, _ = tube(rig, radius=r, ring_segments=64, rings_per_bone=5, cap_rings=16)
    assert enclosed_volume(v64, f64) == pytest.approx(math.pi * r * r * L + 4 / 3 * math.pi * r**3, rel=0.01)


def test_tube_pieces_of_a_branching_rig():
    rig = example("hero")
    v, f, _ = tube(rig, radius=0.02, ring_segments=8, rings_per_bone=2, cap_rings=2)
    # Components: pelvis-torso-neck-head, two clavicles, two arms, jaw, lids, gaze, two brows.
    parent = np.arange(len(v))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for a, b in np.concatenate([f[:, [0, 1]], f[:, [1, 2]]]):
        parent[find(a)] = find(b)
    assert len({find(i) for i in range(len(v))}) == 10


def test_tube_sphere_for_a_rig_of_one_point():
    rig = rig_from_dict({"name": "dot", "bones": [
        {"name": "pivot", "length": 0.0, "origin": [0.1, 0, 0], "tangent": [1, 0, 0], "normal": [0, 1, 0]}]})
    v, f, n = tube(rig, radius=0.01)
    assert_closed_manifold(f)
    np.testing.assert_allclose(np.linalg.norm(v - [0.1, 0, 0], axis=1), 0.01, rtol=1e-12)


@pytest.mark.parametrize("kwargs", [{"radius": 0}, {"radius": -1}, {"radius": float("nan")},
                                    {"ring_segments": 2}, {"rings_per_bone": 0}, {"cap_rings": 0},
                                    {"ring_segments": 7.5}])
def test_tube_rejects_bad_sizes(kwargs):
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        tube(example("arm3"), **kwargs)


# --------------------------------------------------------------------------- load_mesh


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply", ".glb"])
def test_load_mesh_round_trips_a_tube(tmp_path, suffix):
    trimesh = pytest.importorskip("trimesh")
    rig = example("arm3")
    v, f, n = tube(rig, radius=0.02, ring_segments=10, rings_per_bone=3)
    path = tmp_path / f"shell{suffix}"
    trimesh.Trimesh(v, f, process=False).export(path)
    lv, lf, ln = load_mesh(path, rig)
    assert lv.dtype == np.float64 and lf.dtype == np.int64 and ln.shape == lv.shape
    assert lv.shape == v.shape and lf.shape == f.shape
    np.testing.assert_allclose(np.sort(lv, axis=0), np.sort(v, axis=0), atol=1e-6)  # STL stores float32
    np.testing.assert_allclose(np.linalg.norm(ln, axis=1), 1.0, atol=1e-9)
    assert_closed_manifold(lf)


def test_load_mesh_errors(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    rig = example("arm3")
    with pytest.raises(FileNotFoundError, match="no such mesh file"):
        load_mesh(tmp_path / "missing.obj", rig)
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"\x00garbage" * 3)
    with pytest.raises(ValueError, match="bad.stl"):
        load_mesh(bad, rig)
    v, f, _ = tube(rig, radius=0.02, ring_segments=8, rings_per_bone=2)
    mm = tmp_path / "millimetres.ply"
    trimesh.Trimesh(v * 1000, f, process=False).export(mm)
    with pytest.raises(ValueError, match="other units"):
        load_mesh(mm, rig)
    assert load_mesh(mm)[0].shape == v.shape  # without a rig, no size check


# --------------------------------------------------------------------------- weights


def test_bone_distances_match_brute_force(monkeypatch):
    monkeypatch.setattr(weights_mod, "DISTANCE_BLOCK_ROWS", 37)  # several blocks, a ragged last one
    rig = example("hero")  # zero-length bones included: distances to points
    rng = np.random.default_rng(20)
    rest = rig.rest()
    pts = rest[:, :3, 3].mean(axis=0) + rng.normal(scale=0.3, size=(200, 3))
    np.testing.assert_allclose(bone_distances(pts, rig), segment_distances(pts, rig), atol=1e-12)


def test_nearest_weights_pick_the_closest_segment():
    rig = example("hero")
    rng = np.random.default_rng(21)
    pts = rig.rest()[:, :3, 3].mean(axis=0) + rng.normal(scale=0.3, size=(300, 3))
    idx, w = nearest_weights(pts, rig, k=3)
    assert idx.shape == w.shape == (300, 3) and idx.dtype == np.int64
    # Bones that meet at a point (hero's zero-length wrists, necks) tie up to rounding, so
    # compare distances, not which of the tied bones was picked.
    d = segment_distances(pts, rig)
    np.testing.assert_allclose(np.take_along_axis(d, idx[:, :1], axis=1)[:, 0], d.min(axis=1), atol=1e-12)
    np.testing.assert_array_equal(idx[:, 1:], idx[:, :1].repeat(2, axis=1))
    np.testing.assert_array_equal(w, np.repeat([[1.0, 0.0, 0.0]], 300, axis=0))
    assert nearest_weights(pts, rig, k=1)[0].shape == (300, 1)


def test_blend_weights_follow_the_documented_formula():
    rig = example("hero")
    rng = np.random.default_rng(22)
    pts = rig.rest()[:, :3, 3].mean(axis=0) + rng.normal(scale=0.3, size=(150, 3))
    idx, w = blend_weights(pts, rig, k=4, falloff=3.0)
    d = segment_distances(pts, rig)
    dk = np.take_along_axis(d, idx, axis=1)  # the picked bones' distances: the four smallest
    np.testing.assert_allclose(dk, np.sort(d, axis=1)[:, :4], atol=1e-12)
    assert len({tuple(row) for row in map(sorted, idx)}) > 1 and all(len(set(row)) == 4 for row in idx)
    expected = 1.0 / (dk + weights_mod.DISTANCE_EPS_M) ** 3
    np.testing.assert_allclose(w, expected / expected.sum(axis=1, keepdims=True), rtol=1e-10)
    assert np.all(np.diff(w, axis=1) <= 0)  # heaviest first


def test_blend_weights_halve_at_a_joint_and_pad_past_the_bones():
    rig = straight_rig()
    rest = rig.rest()
    joint = rest[1, :3, 3]
    side = rest[0, :3, 1]  # the normal: perpendicular to both bones
    pts = np.array([joint + 0.02 * side, rest[0, :3, 3] + 0.05 * rest[0, :3, 0]])
    idx, w = blend_weights(pts, rig, k=4)
    assert idx.shape == (2, 4)
    np.testing.assert_allclose(w[0], [0.5, 0.5, 0.0, 0.0], atol=1e-12)
    assert w[1, 0] > 0.99 and idx[1, 0] == 0  # on the first bone, far from the second
    np.testing.assert_array_equal(idx[:, 2:], idx[:, :1].repeat(2, axis=1))
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    # A vertex on a bone follows it alone.
    idx_on, w_on = blend_weights(rest[1, :3, 3][None] + 0.1 * rest[1, :3, 0], rig, k=2)
    assert idx_on[0, 0] == 1 and w_on[0, 0] > 1 - 1e-12


@pytest.mark.parametrize("kwargs, field", [({"k": 0}, "k"), ({"k": 2.5}, "k"), ({"falloff": 0}, "falloff")])
def test_blend_weights_reject_bad_parameters(kwargs, field):
    with pytest.raises(ValueError, match=field):
        blend_weights(np.zeros((3, 3)), example("arm3"), **kwargs)


def test_weights_reject_bad_vertices():
    with pytest.raises(ValueError, match=r"vertices: expected shape \(V, 3\), got \(4, 2\)"):
        nearest_weights(np.zeros((4, 2)), example("arm3"))
    with pytest.raises(ValueError, match="vertices: expected finite"):
        blend_weights(np.full((4, 3), np.nan), example("arm3"))


# --------------------------------------------------------------------------- files


def test_save_and_load_weights_round_trip(tmp_path):
    rig = example("arm3")
    rng = np.random.default_rng(23)
    idx, w = blend_weights(rng.normal(scale=0.1, size=(50, 3)), rig)
    path = tmp_path / "arm3.weights.npz"
    save_weights(path, idx, w, rig.bone_names)
    save_weights(path, idx, w, rig.bone_names)  # over an existing file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arm3.weights.npz"]  # no temporary left
    got_idx, got_w, names = load_weights(path)
    np.testing.assert_array_equal(got_idx, idx)
    np.testing.assert_array_equal(got_w, w)
    assert names == rig.bone_names
    got_idx, _, names = load_weights(path, rig)
    np.testing.assert_array_equal(got_idx, idx)


def test_load_weights_remaps_by_bone_name(tmp_path):
    rig = straight_rig((0.1, 0.1, 0.1))  # bones b0, b1, b2
    path = tmp_path / "w.npz"
    save_weights(path, np.array([[0, 1], [2, 0]]), np.array([[0.5, 0.5], [1.0, 0.0]]), ["b2", "b0", "b1"])
    idx, w, names = load_weights(path, rig)
    assert names == ("b0", "b1", "b2")
    np.testing.assert_array_equal(idx, [[2, 0], [1, 2]])
    save_weights(path, np.array([[0]]), np.array([[1.0]]), ["elbow"])
    with pytest.raises(ValueError, match="weights use bones elbow that rig 'straight' does not have"):
        load_weights(path, rig)


def test_weights_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such weights file"):
        load_weights(tmp_path / "none.npz")
    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip")
    with pytest.raises(ValueError, match="junk.npz"):
        load_weights(junk)
    other = tmp_path / "other.npz"
    np.savez(other, something=np.zeros(3))
    with pytest.raises(ValueError, match="not a puppetrig weights file"):
        load_weights(other)
    with pytest.raises(ValueError, match=r"weights: expected shape \(V, K\) = \(2, 2\)"):
        save_weights(tmp_path / "x.npz", np.zeros((2, 2), int), np.zeros((2, 3)), ["a"])
    with pytest.raises(ValueError, match=r"indices: expected values in \[0, 1\)"):
        save_weights(tmp_path / "x.npz", np.ones((2, 2), int), np.zeros((2, 2)), ["a"])
    assert not (tmp_path / "x.npz").exists()
