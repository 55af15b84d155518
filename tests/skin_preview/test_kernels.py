"""Tests for skin_preview.kernels: the numba kernels against skinning's numpy route, and the fallback.

The independent route is skin(..., backend="numpy"), itself tested against the lecture notes'
formulas in test_skinning.py; here every compiled result must equal it within 1e-12.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from skin_preview import kernels
from skin_preview.skinning import skin

from .test_skinning import random_influences, random_rigid, rot_x, unit

ROOT = Path(__file__).resolve().parents[2]

needs_numba = pytest.mark.skipif(not kernels.HAVE_NUMBA, reason="numba is not installed (pip install 'numba>=0.61')")

#: The routes compute the same operations in the same order except the per-bone 3x3 products
#: (BLAS on the numpy route); on shells of ~1 m that leaves ~1e-15.
ATOL = 1e-12


def shell(seed: int, V: int, B: int, K: int = 4, F: int | None = None):
    rng = np.random.default_rng(seed)
    rest = random_rigid(rng, B)
    posed = random_rigid(rng, B if F is None else F * B)
    if F is not None:
        posed = posed.reshape(F, B, 4, 4)
    idx, w = random_influences(rng, V, K, B)
    return rng.normal(scale=0.3, size=(V, 3)), unit(rng, V), idx, w, rest, posed


def twisted_chain(B: int, twist_deg: float):
    """Bones along x, each twisted a further twist_deg / B about it: neighbours share a hemisphere."""
    rest = np.tile(np.eye(4), (B, 1, 1))
    rest[:, 0, 3] = np.arange(B) * 0.1
    posed = np.stack([rot_x(np.radians(twist_deg) * (j + 1) / B) for j in range(B)])
    posed[:, 0, 3] = rest[:, 0, 3]
    return rest, posed


# --------------------------------------------------------------------------- equal to the numpy route


@needs_numba
@pytest.mark.parametrize("method", ["dqs", "lbs"])
@pytest.mark.parametrize("threads", [1, 2])
def test_kernels_equal_the_numpy_route(method, threads):
    # 20k vertices: above PARALLEL_MIN_ROWS, so threads=2 runs the parallel kernel. Random
    # rotations put many bones in opposite hemispheres: the heaviest-influence path runs.
    v, n, idx, w, rest, posed = shell(1, 20_000, 7)
    got_v, got_n = skin(v, idx, w, rest, posed, method, normals=n, backend="numba", threads=threads)
    ref_v, ref_n = skin(v, idx, w, rest, posed, method, normals=n, backend="numpy")
    np.testing.assert_allclose(got_v, ref_v, rtol=0, atol=ATOL)
    np.testing.assert_allclose(got_n, ref_n, rtol=0, atol=ATOL)
    np.testing.assert_allclose(skin(v, idx, w, rest, posed, method, backend="numba", threads=threads), ref_v,
                               rtol=0, atol=ATOL)


@needs_numba
@pytest.mark.parametrize("method", ["dqs", "lbs"])
def test_both_schedulers_give_the_serial_kernels_numbers(method):
    F = 2
    v, n, idx, w, rest, posed = shell(14, 12_000, 6, F=F)
    if method == "dqs":
        bone_dq, sign = kernels.bone_dualquats(rest, posed, 1e-6)
        run = lambda **kw: kernels.dqs(bone_dq, sign, idx, w, v, n, **kw)  # noqa: E731
    else:
        affine = kernels.bone_affines(rest, posed, 1e-6)
        run = lambda **kw: kernels.lbs(affine, idx, w, v, n, **kw)  # noqa: E731
    serial = run(threads=1)
    for scheduler in ("pool", "prange"):
        for a, b in zip(run(threads=2, scheduler=scheduler), serial):
            np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match=r"scheduler: expected one of 'pool', 'prange', got 'omp'"):
        run(threads=2, scheduler="omp")


@needs_numba
@pytest.mark.parametrize("method", ["dqs", "lbs"])
def test_one_hemisphere_shortcut_equals_the_numpy_route(method):
    # A twisted chain: every pair of bones within 180 degrees, no flips: the kernel skips the
    # heaviest-influence search.
    rng = np.random.default_rng(2)
    B, V = 12, 9_000
    rest, posed = twisted_chain(B, 170.0)
    bone_dq, sign = kernels.bone_dualquats(rest, posed[None], 1e-6)
    assert np.all(sign > 0)
    idx, w = random_influences(rng, V, 4, B)
    v, n = rng.normal(scale=0.3, size=(V, 3)), unit(rng, V)
    for threads in (1, 2):
        got = skin(v, idx, w, rest, posed, method, normals=n, backend="numba", threads=threads)
        ref = skin(v, idx, w, rest, posed, method, normals=n, backend="numpy")
        for a, b in zip(got, ref):
            np.testing.assert_allclose(a, b, rtol=0, atol=ATOL)


@needs_numba
def test_antipodal_bones_follow_the_heaviest_bone_like_the_numpy_route():
    # The three-bone case of test_skinning: the 100-degree bone lies in the identity's
    # hemisphere but opposite the heaviest (200-degree) bone's.
    rest = np.tile(np.eye(4), (3, 1, 1))
    posed = np.stack([np.eye(4), rot_x(np.radians(100)), rot_x(np.radians(200))])
    q = np.array([[1.0, 0.02, 0.0]] * 4)
    n = np.array([[0.0, 1.0, 0.0]] * 4)
    idx = np.array([[0, 1, 2], [0, 1, 2], [2, 0, 1], [1, 2, 0]])
    w = np.array([[0.2, 0.2, 0.6], [0.45, 0.1, 0.45], [0.5, 0.5, 0.0], [0.3, 0.3, 0.4]])
    got = skin(q, idx, w, rest, posed, "dqs", normals=n, backend="numba")
    ref = skin(q, idx, w, rest, posed, "dqs", normals=n, backend="numpy")
    for a, b in zip(got, ref):
        np.testing.assert_allclose(a, b, rtol=0, atol=ATOL)
    angle = np.degrees(np.arctan2(got[0][0, 2], got[0][0, 1]))
    assert -160 < angle < -140


@needs_numba
def test_dqs_kernel_is_independent_of_each_bones_sign():
    rng = np.random.default_rng(3)
    v, n, idx, w, rest, posed = shell(3, 500, 5)
    bone_dq, sign = kernels.bone_dualquats(rest, posed[None], 1e-6)
    flipped = bone_dq * np.where(rng.random(5) < 0.5, -1.0, 1.0)[None, :, None]
    a = kernels.dqs(bone_dq, sign, idx, w, v, n)
    b = kernels.dqs(flipped, kernels.hemisphere_signs(flipped), idx, w, v, n)
    for x, y in zip(a, b):
        np.testing.assert_allclose(x, y, rtol=0, atol=ATOL)


@needs_numba
@pytest.mark.parametrize("method", ["dqs", "lbs"])
def test_frame_batches_equal_one_call_per_frame_and_the_numpy_route(method):
    F = 3
    v, n, idx, w, rest, posed = shell(4, 9_000, 6, F=F)
    got_v, got_n = skin(v, idx, w, rest, posed, method, normals=n, threads=2)
    assert got_v.shape == got_n.shape == (F, 9_000, 3)
    ref_v, ref_n = skin(v, idx, w, rest, posed, method, normals=n, backend="numpy")
    np.testing.assert_allclose(got_v, ref_v, rtol=0, atol=ATOL)
    np.testing.assert_allclose(got_n, ref_n, rtol=0, atol=ATOL)
    for f in range(F):
        one_v, one_n = skin(v, idx, w, rest, posed[f], method, normals=n, threads=1)
        np.testing.assert_array_equal(got_v[f], one_v)
        np.testing.assert_array_equal(got_n[f], one_n)


@needs_numba
@pytest.mark.parametrize("method", ["dqs", "lbs"])
def test_unnormalised_weights_and_odd_layouts_equal_the_numpy_route(method):
    v, n, idx, w, rest, posed = shell(5, 3_000, 8, K=3)
    rng = np.random.default_rng(5)
    scaled = w * rng.uniform(0.1, 10.0, size=(len(w), 1))
    args = [np.asfortranarray(v), idx.astype(np.int32), scaled[:, ::-1][:, ::-1], rest, posed]
    for a in args:
        a.flags.writeable = False
    got = skin(*args, method, normals=n[::1], backend="numba")
    ref = skin(*args, method, normals=n, backend="numpy")
    for a, b in zip(got, ref):
        np.testing.assert_allclose(a, b, rtol=0, atol=ATOL)


@needs_numba
def test_lbs_normals_at_a_singular_blend_are_zero_on_both_routes():
    rest, posed = np.tile(np.eye(4), (2, 1, 1)), np.stack([np.eye(4), rot_x(np.pi)])
    q, n = np.array([[0.5, 0.02, 0.0]]), np.array([[0.0, 1.0, 0.0]])
    idx, w = np.array([[0, 1]]), np.array([[0.5, 0.5]])
    _, got = skin(q, idx, w, rest, posed, "lbs", normals=n, backend="numba")
    _, ref = skin(q, idx, w, rest, posed, "lbs", normals=n, backend="numpy")
    np.testing.assert_array_equal(np.abs(got), np.abs(ref))
    assert not np.any(got)


@needs_numba
def test_bone_data_equals_the_numpy_route():
    v, n, idx, w, rest, posed = shell(6, 10, 9, F=2)
    bone_dq, sign = kernels.bone_dualquats(rest, posed, 1e-6)
    affine = kernels.bone_affines(rest, posed, 1e-6)
    S = posed @ np.linalg.inv(rest)
    np.testing.assert_allclose(affine, S[..., :3, :].reshape(2, 9, 12), rtol=0, atol=ATOL)
    real = Rotation.from_matrix(S[..., :3, :3].reshape(-1, 3, 3)).as_quat()[:, [3, 0, 1, 2]]
    real *= np.where(real[:, :1] < 0, -1.0, 1.0)
    np.testing.assert_allclose(bone_dq[..., :4].reshape(-1, 4), real, rtol=0, atol=ATOL)
    np.testing.assert_array_equal(sign, kernels.hemisphere_signs(bone_dq))


# --------------------------------------------------------------------------- checks, threads


def _bad_cases():
    v, n, idx, w, rest, posed = shell(7, 50, 4)
    cases = {}

    def case(name, **change):
        args = dict(vertices=v, bone_indices=idx, bone_weights=w, rest=rest, posed=posed, normals=n)
        for key, fn in change.items():
            args[key] = fn(args[key].copy())
        cases[name] = args

    def put(index, value):
        def change(a):
            a[index] = value
            return a
        return change

    case("vertex NaN", vertices=put((7, 1), np.nan))
    case("vertex inf", vertices=put((49, 0), np.inf))
    case("index >= B", bone_indices=put((3, 2), 4))
    case("negative index", bone_indices=put((0, 0), -1))
    case("NaN weight", bone_weights=put((5, 1), np.nan))
    case("inf weight", bone_weights=put((5, 1), np.inf))
    case("negative weight", bone_weights=put((9, 0), -0.1))
    case("zero row", bone_weights=put(11, 0.0))
    case("normal NaN", normals=put((2, 2), np.nan))
    case("posed scaled", posed=put((1, 0, 0), 2.0))
    case("rest bottom row", rest=put((0, 3, 1), 1.0))
    case("posed NaN", posed=put((2, 1, 3), np.nan))
    return cases


BAD = _bad_cases()


@needs_numba
@pytest.mark.parametrize("method", ["dqs", "lbs"])
@pytest.mark.parametrize("case", BAD)
def test_bad_inputs_raise_the_numpy_routes_value_error(method, case):
    with pytest.raises(ValueError) as numpy_error:
        skin(**BAD[case], method=method, backend="numpy")
    with pytest.raises(ValueError) as numba_error:
        skin(**BAD[case], method=method, backend="numba", threads=1)
    assert str(numba_error.value) == str(numpy_error.value)
    assert not isinstance(numba_error.value, kernels.InvalidInput)


@needs_numba
@pytest.mark.parametrize("scheduler", ["pool", "prange"])
def test_kernels_report_invalid_input_on_several_threads_too(scheduler):
    v, n, idx, w, rest, posed = shell(8, 20_000, 4)
    bone_dq, sign = kernels.bone_dualquats(rest, posed[None], 1e-6)
    bad = idx.copy()
    bad[15_001, 3] = 4
    with pytest.raises(kernels.InvalidInput, match="vertex 15001"):
        kernels.dqs(bone_dq, sign, bad, w, v, threads=2, scheduler=scheduler)
    with pytest.raises(kernels.InvalidInput, match="vertex 15001"):
        kernels.lbs(kernels.bone_affines(rest, posed[None], 1e-6), bad, w, v, threads=2, scheduler=scheduler)


@needs_numba
def test_threads_are_checked_and_the_pool_size_restored():
    import numba

    v, n, idx, w, rest, posed = shell(9, 10_000, 4)
    before = numba.get_num_threads()
    bone_dq, sign = kernels.bone_dualquats(rest, posed[None], 1e-6)
    skin(v, idx, w, rest, posed, "dqs", threads=1)
    skin(v, idx, w, rest, posed, "dqs", threads=min(2, numba.config.NUMBA_NUM_THREADS))
    kernels.dqs(bone_dq, sign, idx, w, v, threads=min(2, numba.config.NUMBA_NUM_THREADS), scheduler="prange")
    assert numba.get_num_threads() == before
    assert kernels.resolve_threads(None) == before
    for bad in (0, numba.config.NUMBA_NUM_THREADS + 1, 1.5, True):
        with pytest.raises(ValueError, match="threads: expected an integer"):
            skin(v, idx, w, rest, posed, "dqs", threads=bad)


@needs_numba
@pytest.mark.parametrize("scheduler", ["pool", "prange"])
def test_calls_from_several_python_threads_at_once_are_safe(scheduler):
    # numba's workqueue layer terminates the process on concurrent prange launches (the
    # kernels serialise theirs); the pool is shared by all callers.
    from concurrent.futures import ThreadPoolExecutor

    v, n, idx, w, rest, posed = shell(13, 20_000, 5)
    bone_dq, sign = kernels.bone_dualquats(rest, posed[None], 1e-6)
    ref = kernels.dqs(bone_dq, sign, idx, w, v, n, threads=1)
    with ThreadPoolExecutor(4) as callers:
        outs = list(callers.map(lambda _: kernels.dqs(bone_dq, sign, idx, w, v, n, threads=2, scheduler=scheduler),
                                range(12)))
    for out in outs:
        for a, b in zip(out, ref):
            np.testing.assert_array_equal(a, b)


def test_unknown_backend_is_a_value_error():
    v, n, idx, w, rest, posed = shell(10, 10, 2)
    with pytest.raises(ValueError, match=r"backend: expected one of 'auto', 'numpy', 'numba', got 'cuda'"):
        skin(v, idx, w, rest, posed, backend="cuda")


# --------------------------------------------------------------------------- without numba


@pytest.fixture
def no_numba(monkeypatch):
    monkeypatch.setattr(kernels, "HAVE_NUMBA", False)


@pytest.mark.parametrize("method", ["nearest", "dqs", "lbs"])
def test_without_numba_skin_runs_the_numpy_route(no_numba, method):
    v, n, idx, w, rest, posed = shell(11, 2_000, 5, F=2)
    got = skin(v, idx, w, rest, posed, method, normals=n, threads=None)
    ref = skin(v, idx, w, rest, posed, method, normals=n, backend="numpy")
    for a, b in zip(got, ref):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ImportError, match="numba does not import"):
        skin(v, idx, w, rest, posed, method, backend="numba")


def test_without_numba_the_kernel_entry_points_fall_back(monkeypatch):
    v, n, idx, w, rest, posed = shell(12, 3_000, 5, F=2)
    w = w * 3.0  # unnormalised: dqs ignores the scale, lbs divides by it
    ref_v, ref_n = skin(v, idx, w, rest, posed, "dqs", normals=n, backend="numpy")
    ref_lbs = skin(v, idx, w, rest, posed, "lbs", normals=n, backend="numpy")
    monkeypatch.setattr(kernels, "HAVE_NUMBA", False)
    bone_dq, sign = kernels.bone_dualquats(rest, posed, 1e-6)
    got_v, got_n = kernels.dqs(bone_dq, sign, idx, w, v, n)
    np.testing.assert_allclose(got_v, ref_v, rtol=0, atol=ATOL)
    np.testing.assert_allclose(got_n, ref_n, rtol=0, atol=ATOL)
    got = kernels.lbs(kernels.bone_affines(rest, posed, 1e-6), idx, w, v, n)
    for a, b in zip(got, ref_lbs):
        np.testing.assert_allclose(a, b, rtol=0, atol=ATOL)
    assert kernels.resolve_threads(None) == 1


def test_importing_skin_preview_imports_no_numba_trimesh_or_mujoco():
    # numba is imported by the first call that needs it (kernels.HAVE_NUMBA), not by the import
    code = "import sys, skin_preview; print(sorted(m for m in ('numba', 'trimesh', 'mujoco') if m in sys.modules))"
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"
