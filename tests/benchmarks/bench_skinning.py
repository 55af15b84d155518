"""Skinning speed beside its peers, on one shell: DQS and LBS, 10k / 100k / 1M vertices.

The shell is an open tube along x (rings of vertices, quads between them) around a chain of
32 bones, 4 influences per vertex (Gaussian in the distance to the 4 nearest bone centres),
posed with a 150 degree twist and a 90 degree bend spread along the chain. Everything runs on
the same arrays, in one process, side by side (other users share this machine's 2 cores:
compare ratios within a run, not figures across runs):

- ours, ``skin_preview.skin``: the numpy route and the numba kernels on 1 and 2 threads,
  through the public function (checks included), float64; and the kernels' ``prange``
  scheduler on numba's threading layer (skin() uses the thread-pool scheduler);
- libigl (PyPI ``libigl``): LBS as ``M @ T`` with ``M = igl.lbs_matrix(V, W)``, float64; the
  one-time build of M is timed apart. The wheel has no ``dqs``; the issue's figure for C++
  ``igl::dqs``, ~11 M vertices/s at 1M, is the DQS yardstick;
- Blender (PyPI ``bpy==5.0.1``, pins numpy < 2): the Armature modifier without (LBS) and with
  Preserve Volume (DQS), float32, both cores, in its own venv ``.bench/bpy-venv`` (created here
  with ``python3.11`` on first use unless PUPPETRIG_BENCH_NO_INSTALL is set), driven by
  ``blender_skin.py``; timed per evaluated-depsgraph update and read of the positions.

Results are checked against each other: numba vs numpy (float64: within 1e-9), libigl vs our
LBS (1e-9), Blender vs ours (float32 precision: within FLOAT32_ATOL_M).
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from skin_preview.skinning import skin

from .timing import fmt, median_seconds

ROOT = Path(__file__).resolve().parents[2]
BPY_VENV = ROOT / ".bench" / "bpy-venv"
BPY_SPEC = "bpy==5.0.1"
BLENDER_SCRIPT = Path(__file__).with_name("blender_skin.py")

N_BONES = 32
K = 4
BONE_LENGTH_M = 0.02
RADIUS_M = 0.03
TWIST_RAD = np.radians(150.0)
BEND_RAD = np.radians(90.0)
#: (vertices, vertices per ring)
SIZES = ((10_000, 100), (100_000, 250), (1_000_000, 1000))

#: Blender keeps positions and weights in float32 (eps 1.2e-7): on a shell within ~0.5 m of the
#: origin that is ~6e-8 m per rounding, and a blend of four 4x4 products adds a few of them.
FLOAT32_ATOL_M = 2e-6
#: float64 routes that compute the same thing in another order (numba vs numpy, libigl vs ours).
FLOAT64_ATOL_M = 1e-9


# --------------------------------------------------------------------------- the shell and pose


def _translation(x: float, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    M = np.eye(4)
    M[:3, 3] = x, y, z
    return M


def _rotation(axis: int, angle: float) -> np.ndarray:
    M = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    M[i, i], M[i, j], M[j, i], M[j, j] = c, -s, s, c
    return M


def tube_shell(n_vertices: int, around: int):
    """vertices (V, 3), quads (F, 4), normals (V, 3), bone_indices (V, K), bone_weights (V, K), rest (B, 4, 4)."""
    rings = n_vertices // around
    length = N_BONES * BONE_LENGTH_M
    x = np.linspace(0.0, length, rings)
    theta = 2 * np.pi * np.arange(around) / around
    c, s = np.cos(theta), np.sin(theta)
    vertices = np.stack(np.broadcast_arrays(x[:, None], RADIUS_M * c, RADIUS_M * s), axis=-1).reshape(-1, 3)
    normals = np.stack(np.broadcast_arrays(0.0 * x[:, None], c, s), axis=-1).reshape(-1, 3)
    ring = np.arange(rings - 1)[:, None] * around
    a = np.arange(around)
    b = (a + 1) % around
    quads = np.stack([ring + a, ring + b, ring + around + b, ring + around + a], axis=-1).reshape(-1, 4)
    centres = (np.arange(N_BONES) + 0.5) * BONE_LENGTH_M
    near = np.sort(np.argsort(np.abs(x[:, None] - centres), axis=1)[:, :K], axis=1)  # (rings, K)
    w = np.exp(-(((x[:, None] - centres[near]) / BONE_LENGTH_M) ** 2))
    w /= w.sum(axis=1, keepdims=True)
    idx = np.repeat(near, around, axis=0)
    weights = np.repeat(w, around, axis=0)
    rest = np.stack([_translation(j * BONE_LENGTH_M) for j in range(N_BONES)])
    return vertices, quads, normals, idx, weights, rest


def twisted_pose() -> np.ndarray:
    """(B, 4, 4) posed bone -> world: each joint twists about and bends off its bone's x axis."""
    joint = _rotation(2, BEND_RAD / N_BONES) @ _rotation(0, TWIST_RAD / N_BONES)
    posed = [_translation(0.05, 0.02, -0.01) @ joint]
    for _ in range(1, N_BONES):
        posed.append(posed[-1] @ _translation(BONE_LENGTH_M) @ joint)
    return np.stack(posed)


# --------------------------------------------------------------------------- timing helpers


def _samples(fn, repeat: int, warmup: int = 2) -> list[float]:
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        out.append(time.perf_counter() - start)
    return out


def _rate(V: int, seconds: float, best: float | None = None) -> str:
    text = f"{fmt(seconds):>9}  {V / seconds / 1e6:6.1f} M vertices/s"
    return text if best is None else f"{text}  (best {fmt(best)})"


class _OtherLoad:
    """CPU time that other processes took while the benchmark ran, from /proc/stat (Linux)."""

    def __init__(self):
        self.start = self._read()

    @staticmethod
    def _read():
        try:
            with open("/proc/stat") as f:
                fields = [int(x) for x in f.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        busy = sum(fields) - fields[3] - fields[4]  # all but idle and iowait, in clock ticks
        t = os.times()
        ours = t.user + t.system + t.children_user + t.children_system
        return busy / os.sysconf("SC_CLK_TCK"), ours, time.perf_counter()

    def row(self) -> tuple[str, str]:
        end = self._read()
        if self.start is None or end is None:
            return ("other processes' CPU use during this run", "unknown (no /proc/stat)")
        busy, ours, wall = (b - a for a, b in zip(self.start, end))
        share = max(0.0, busy - ours) / (wall * (os.cpu_count() or 1))
        return ("other processes' CPU use during this run (of all cores)", f"{share:.0%}")


def _size_label(V: int) -> str:
    return f"{V // 1000}k" if V < 1_000_000 else f"{V // 1_000_000}M"


# --------------------------------------------------------------------------- peers


def _libigl():
    try:
        import igl
    except ImportError:
        return None
    return igl


def _bpy_python() -> tuple[Path | None, str]:
    """The bpy venv's python, creating the venv on first use; or None and why not."""
    python = BPY_VENV / "bin" / "python"
    if python.exists():
        ok = subprocess.run([str(python), "-c", "import bpy"], capture_output=True, timeout=120)
        if ok.returncode == 0:
            return python, ""
    if os.environ.get("PUPPETRIG_BENCH_NO_INSTALL"):
        return None, f"no {BPY_VENV.relative_to(ROOT)} and PUPPETRIG_BENCH_NO_INSTALL is set"
    base = shutil.which("python3.11")
    if base is None:
        return None, "python3.11 not found (bpy 5.0.1 has wheels for CPython 3.11 only)"
    BPY_VENV.parent.mkdir(exist_ok=True)
    (BPY_VENV.parent / ".gitignore").write_text("*\n")  # keeps .bench/ out of git
    try:
        subprocess.run([base, "-m", "venv", str(BPY_VENV)], check=True, capture_output=True, timeout=300)
        subprocess.run([str(python), "-m", "pip", "install", "-q", BPY_SPEC], check=True, capture_output=True,
                       timeout=1200)
    except (subprocess.CalledProcessError, subprocess.TimeoutExpired) as exc:
        tail = getattr(exc, "stderr", b"") or b""
        return None, f"pip install {BPY_SPEC} failed: {tail.decode(errors='replace').strip().splitlines()[-1:]}"
    return python, ""


def _blender(python: Path, data: Path, repeat: int) -> dict:
    run = subprocess.run([str(python), str(BLENDER_SCRIPT), str(data), "--repeat", str(repeat)],
                         capture_output=True, text=True, timeout=600)
    if run.returncode != 0:
        raise RuntimeError(f"blender_skin.py failed: {run.stderr.strip()[-500:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- the benchmark


def run() -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    notes: list[tuple[str, str]] = []
    posed = twisted_pose()
    igl = _libigl()
    if igl is None:
        notes.append(("libigl", "skipped: not installed (pip install libigl)"))
    bpy_python, why = _bpy_python()
    if bpy_python is None:
        notes.append(("Blender bpy", f"skipped: {why}"))
    from skin_preview import kernels

    if not kernels.HAVE_NUMBA:
        notes.append(("numba", "not installed: the numba rows are skipped"))
    results: dict[tuple[str, int], float] = {}
    load = _OtherLoad()

    for V, around in SIZES:
        size = _size_label(V)
        vertices, quads, normals, idx, w, rest = tube_shell(V, around)
        S = posed @ np.linalg.inv(rest)
        repeat = 15 if V <= 100_000 else 5
        ref = {}
        for method in ("dqs", "lbs"):
            name = method.upper()
            ref[method] = skin(vertices, idx, w, rest, posed, method, backend="numpy")
            t = median_seconds(lambda: skin(vertices, idx, w, rest, posed, method, backend="numpy"),
                               repeat=max(3, repeat // 2))
            results[("numpy " + method, V)] = t
            rows.append((f"{size} {name} ours, numpy", _rate(V, t)))
            if kernels.HAVE_NUMBA:
                err = 0.0
                for threads in (1, 2):
                    got = skin(vertices, idx, w, rest, posed, method, threads=threads)
                    err = max(err, float(np.max(np.abs(got - ref[method]))))
                    if err > FLOAT64_ATOL_M:
                        raise AssertionError(f"{size} {name}: numba differs from numpy by {err:.3g} m")
                    samples = _samples(lambda: skin(vertices, idx, w, rest, posed, method, threads=threads),
                                       repeat=repeat)
                    t = statistics.median(samples)
                    results[(f"numba{threads} {method}", V)] = t
                    rows.append((f"{size} {name} ours, numba, {threads} thread{'s' if threads > 1 else ''}",
                                 _rate(V, t, min(samples))))
                t, best, err_p = _prange(vertices, idx, w, rest, posed, method, ref[method], repeat)
                results[(f"prange2 {method}", V)] = t
                rows.append((f"{size} {name} ours, numba prange, 2 threads ({_layer()} layer)", _rate(V, t, best)))
                rows.append((f"{size} {name}   max |numba - numpy|", f"{max(err, err_p):.1e} m"))

        if V == 100_000 and kernels.HAVE_NUMBA:  # before libigl's threaded OpenBLAS gemm (see kernels)
            rows += _live_desk(vertices, normals, idx, w, rest, posed)
            rows += _openblas_pitfall(vertices, idx, w, rest, posed)

        if igl is not None:
            W = np.zeros((V, N_BONES))
            np.put_along_axis(W, idx, w, axis=1)
            start = time.perf_counter()
            M = igl.lbs_matrix(vertices, W)
            build_s = time.perf_counter() - start
            T = np.concatenate([S[j, :3, :].T for j in range(N_BONES)], axis=0)  # (4B, 3): bone-major [R | t]^T
            err = float(np.max(np.abs(M @ T - ref["lbs"])))
            if err > FLOAT64_ATOL_M:
                raise AssertionError(f"{size} LBS: libigl differs from ours by {err:.3g} m")
            t = median_seconds(lambda: M @ T, repeat=repeat)
            results[("igl lbs", V)] = t
            rows.append((f"{size} LBS libigl, M @ T (OpenBLAS, 2 threads)", _rate(V, t)))
            rows.append((f"{size} LBS libigl, one-time M = lbs_matrix(V, W) ({M.nbytes / 2**20:.0f} MiB)",
                         fmt(build_s)))
            rows.append((f"{size} LBS   max |libigl - ours|", f"{err:.1e} m"))
            del M, W

        if bpy_python is not None:
            with tempfile.TemporaryDirectory(prefix="puppetrig-bpy-") as tmp:
                data = Path(tmp)
                for name, array in (("vertices", vertices), ("faces", quads), ("bone_indices", idx),
                                    ("bone_weights", w), ("skinning", S),
                                    ("heads", rest[:, :3, 3]), ("tails", rest[:, :3, 3] + [BONE_LENGTH_M, 0, 0])):
                    np.save(data / f"{name}.npy", array)
                blender = _blender(bpy_python, data, repeat=repeat)
                for method in ("dqs", "lbs"):
                    got = np.load(data / f"blender_{method}.npy").astype(np.float64)
                    err = float(np.max(np.abs(got - ref[method])))
                    t = blender[f"{method}_s"]
                    results[(f"blender {method}", V)] = t
                    rows.append((f"{size} {method.upper()} Blender {blender['version']} Armature modifier",
                                 _rate(V, t, blender[f"{method}_best_s"])))
                    rows.append((f"{size} {method.upper()}   max |Blender - ours|"
                                 f" ({'ok' if err <= FLOAT32_ATOL_M else 'OVER'} <= {FLOAT32_ATOL_M:g})",
                                 f"{err:.1e} m"))
                rows.append((f"{size}     Blender depsgraph update + read, no re-evaluation",
                             fmt(blender["dqs_read_only_s"])))
                rows.append((f"{size}     Blender scene setup (once)", fmt(blender["setup_s"])))


    rows += _ratios(results)
    if kernels.HAVE_NUMBA:
        import numba

        rows.append(("numba threading layer (prange rows)", f"{_layer()} (numba {numba.__version__})"))
    return rows + [load.row()] + notes


def _layer() -> str:
    import numba

    try:
        return numba.threading_layer()
    except ValueError:  # not started yet
        return "default"


def _prange(vertices, idx, w, rest, posed, method, ref, repeat):
    """kernels.dqs / kernels.lbs with scheduler="prange", bone preparation included as in skin()."""
    from kinematics.rotation_matrix import ORTHONORMAL_ATOL
    from skin_preview import kernels

    frames = posed[None]
    if method == "dqs":
        def call():
            bone_dq, sign = kernels.bone_dualquats(rest, frames, ORTHONORMAL_ATOL)
            return kernels.dqs(bone_dq, sign, idx, w, vertices, threads=2, scheduler="prange")[0][0]
    else:
        def call():
            affine = kernels.bone_affines(rest, frames, ORTHONORMAL_ATOL)
            return kernels.lbs(affine, idx, w, vertices, threads=2, scheduler="prange")[0][0]
    err = float(np.max(np.abs(call() - ref)))
    samples = _samples(call, repeat=repeat)
    return statistics.median(samples), min(samples), err


def _best(results, method: str, V: int) -> tuple[str, float]:
    """Our fastest skin() route (pool scheduler), by median: (label, seconds)."""
    ours = {k: t for (k, n), t in results.items() if n == V and k.startswith("numba") and k.endswith(method)}
    key = min(ours, key=ours.get)
    return f"numba {key[5]}T", ours[key]


def _ratios(results) -> list[tuple[str, str]]:
    rows = []
    if not any(k.startswith("numba") for k, _ in results):
        return rows
    for method in ("dqs", "lbs"):
        for V, peer, label in ((100_000, f"blender {method}", "Blender"), (1_000_000, "igl lbs", "libigl")):
            if (peer, V) not in results or (method == "dqs" and peer == "igl lbs"):
                continue
            which, t = _best(results, method, V)
            rows.append((f"speed-up {method.upper()} {_size_label(V)}, ours ({which}) vs {label} (goal 2x)",
                         f"{results[(peer, V)] / t:.2f}x"))
    if ("numba2 dqs", 1_000_000) in results:
        which, t = _best(results, "dqs", 1_000_000)
        rows.append((f"speed-up DQS 1M, ours ({which}) vs C++ igl::dqs's ~11 M/s (issue; goal 2x)",
                     f"{1_000_000 / t / 11e6:.2f}x"))
    for method in ("dqs", "lbs"):
        for V, _ in SIZES:
            if (f"numpy {method}", V) in results and (f"numba2 {method}", V) in results:
                which, t = _best(results, method, V)
                rows.append((f"speed-up {method.upper()} {_size_label(V)}, numba ({which}) vs our numpy",
                             f"{results[(f'numpy {method}', V)] / t:.1f}x"))
    return rows


def _live_desk(vertices, normals, idx, w, rest, posed) -> list[tuple[str, str]]:
    """What the live desk pays per frame: 100k-vertex DQS with normals, default threads (goal < 5 ms)."""
    samples = _samples(lambda: skin(vertices, idx, w, rest, posed, "dqs", normals=normals), repeat=60)
    return [("live desk: 100k DQS + normals, default threads: median", fmt(statistics.median(samples))),
            ("live desk:   p90", fmt(float(np.percentile(samples, 90))))]


def _openblas_pitfall(vertices, idx, w, rest, posed) -> list[tuple[str, str]]:
    """2-thread numba skinning started right after a 2-thread OpenBLAS gemm, and the remedy.

    Per scheduler, three phases of 20 calls: no BLAS at all; a 600x600 gemm on 2 OpenBLAS
    threads before each call; the same gemm under threadpool_limits(1) (skipped without
    threadpoolctl). Phases, not turns: leaving threadpool_limits wakes OpenBLAS's threads too.
    """
    from kinematics.rotation_matrix import ORTHONORMAL_ATOL
    from skin_preview import kernels

    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        threadpool_limits = None
    A = np.random.default_rng(0).normal(size=(600, 600))

    def pool():
        skin(vertices, idx, w, rest, posed, "dqs", threads=2)

    def prange():
        bone_dq, sign = kernels.bone_dualquats(rest, posed[None], ORTHONORMAL_ATOL)
        kernels.dqs(bone_dq, sign, idx, w, vertices, threads=2, scheduler="prange")

    def limited():
        with threadpool_limits(1, "blas"):
            A @ A

    phases = {"alone": None, "after": lambda: A @ A, "limited": limited if threadpool_limits else None}
    rows = []
    for run, call in (("pool", pool), ("prange", prange)):  # OpenMP's idle workers spin too: pool first
        med = {}
        for key, before in phases.items():
            if key == "limited" and threadpool_limits is None:
                continue
            samples = []
            for _ in range(20):
                if before is not None:
                    before()
                start = time.perf_counter()
                call()
                samples.append(time.perf_counter() - start)
            med[key] = fmt(statistics.median(samples))
        rows += [(f"100k DQS numba {run}, 2 threads, no BLAS around (median of 20)", med["alone"]),
                 ("  ... each right after a 2-thread OpenBLAS 600x600 gemm", med["after"]),
                 ("  ... each after that gemm under threadpool_limits(1, 'blas')",
                  med.get("limited", "skipped: no threadpoolctl"))]
    return rows
