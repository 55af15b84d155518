"""Our bone heat against Blender's automatic weights on the same shell and bones (Blender 5.0.1's bpy).

For each shell (arm3's tube; the head's sculpt): our ``heat_weights`` (k = 4) and Blender's
``parent_set(type='ARMATURE_AUTO')`` (tests/benchmarks/blender_heat.py, run in the bpy venv that
bench_skinning.py makes), Blender's rows renormalised as its Armature modifier does. Reported: the mean over
vertices of ``sum_j |w_ours - w_blender| / 2`` (0 the same, 1 disjoint), the fraction of vertices whose
heaviest bone agrees, and under an example show the distance between the shell skinned (DQS, our skinning)
with either set of weights, mm, max and median over vertices and frames; and both computations' times.
Blender keeps every weight above 0.025 (no cap on the influences): so the comparison caps its rows to the
same 4 heaviest first, and reports the uncapped difference too.
"""

from __future__ import annotations

import json
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from controller.show import load_show
from kinematics import load_rig
from skin_preview.heat import heat_weights
from skin_preview.shell import shell_for
from skin_preview.skinning import skin

from .bench_skinning import _bpy_python
from .timing import median_seconds

HERE = Path(__file__).resolve().parent
CONFIGS = HERE.parents[1] / "configs"
SCRIPT = HERE / "blender_heat.py"
#: (label, rig, show, frames): the shells compared.
CASES = (("arm3 tube", "arm3.yaml", "wave.yaml", 40), ("head sculpt", "head.yaml", "expressions.yaml", 40),
         ("hero sculpt", "hero.yaml", "bow.yaml", 20))
#: Blender deletes a bone of no length: a zero-length bone gets this much, metres, along its tangent.
MIN_BONE_M = 1e-4
K = 4


def _write(data: Path, rig, shell) -> None:
    rest = rig.rest()
    heads = rest[:, :3, 3]
    lengths = np.maximum([b.length for b in rig.bones], MIN_BONE_M)
    parents = np.array([b.parent for b in rig.bones], dtype=np.int64)
    np.save(data / "vertices.npy", shell.vertices)
    np.save(data / "faces.npy", np.asarray(shell.faces, dtype=np.int64))
    np.save(data / "heads.npy", heads)
    np.save(data / "tails.npy", heads + lengths[:, None] * rest[:, :3, 0])
    np.save(data / "parents.npy", parents)


def _blender(python: Path, data: Path, scale: float = 1.0) -> dict:
    run = subprocess.run([str(python), str(SCRIPT), str(data), "--scale", str(scale)], capture_output=True, text=True,
                         timeout=900, check=False)
    if run.returncode != 0:
        raise RuntimeError(f"blender_heat.py failed: {run.stderr.strip()[-500:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def _dense(idx: np.ndarray, w: np.ndarray, n_bones: int) -> np.ndarray:
    W = np.zeros((len(idx), n_bones))
    np.add.at(W, (np.repeat(np.arange(len(idx)), idx.shape[1]), idx.ravel()), w.ravel())
    return W


def _capped(W: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Each row's k heaviest, renormalised: (idx, w) as our shells carry them."""
    idx = np.argsort(-W, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(W, idx, axis=1)
    total = w.sum(axis=1, keepdims=True)
    return idx, np.where(total > 0, w / np.where(total > 0, total, 1), 0)


def _deformation_mm(rig, show, frames, vertices, ours, theirs) -> tuple[float, float]:
    rest = rig.rest()
    gaps = []
    for angles in show.sample(np.linspace(0, show.duration, frames)):
        posed = rig.forward(angles)
        gaps.append(np.linalg.norm(skin(vertices, *ours, rest, posed, "dqs")
                                   - skin(vertices, *theirs, rest, posed, "dqs"), axis=1))
    gaps = np.concatenate(gaps) * 1000
    return float(gaps.max()), float(np.median(gaps))


def _case(python: Path, label: str, rig_file: str, show_file: str, frames: int) -> list[tuple[str, str]]:
    rig = load_rig(CONFIGS / "rigs" / rig_file)
    shell = shell_for(rig)
    ours_s = median_seconds(lambda: heat_weights(shell.vertices, shell.faces, rig, k=K), repeat=3)  # warmed: numba
    ours = heat_weights(shell.vertices, shell.faces, rig, k=K)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp)
        _write(data, rig, shell)
        report = _blender(python, data)
        raw = np.load(data / "blender_weights.npy").astype(np.float64)
    B, V = rig.n_bones, len(shell.vertices)
    total = raw.sum(axis=1, keepdims=True)
    blender = np.where(total > 0, raw / np.where(total > 0, total, 1), 0)
    theirs = _capped(blender, K)
    W_ours, W_theirs = _dense(*ours, B), _dense(*theirs, B)
    diff = 0.5 * np.abs(W_ours - W_theirs).sum(axis=1)
    diff_all = 0.5 * np.abs(W_ours - blender).sum(axis=1)
    dominant = np.mean(W_ours.argmax(axis=1) == blender.argmax(axis=1))
    worst, median = _deformation_mm(rig, load_show(CONFIGS / "shows" / show_file), frames, shell.vertices,
                                    ours, theirs)
    name = f"{label} ({V} vertices, {B} bones)"
    return [
        (f"{name}: mean weight difference, both capped to {K}", f"{diff.mean():.3f} (p95 {np.quantile(diff, 0.95):.3f})"),
        (f"{name}: the same, Blender uncapped", f"{diff_all.mean():.3f}"),
        (f"{name}: dominant bone agrees", f"{100 * dominant:.1f} % of vertices"),
        (f"{name}: shell gap under {show_file} ({frames} frames, DQS)", f"max {worst:.2f} mm, median {median:.3f} mm"),
        (f"{name}: vertices Blender left unweighted", str(report["unweighted"])),
        (f"{name}: heat time ours / Blender {report['version']}", f"{ours_s:.2f} s / {report['heat_s']:.2f} s"),
    ]


def run() -> list[tuple[str, str]]:
    python, why = _bpy_python()
    if python is None:
        return [("Blender bone heat", f"skipped: {why}")]
    rows = []
    for case in CASES:
        try:
            rows += _case(python, *case)
        except RuntimeError as exc:
            rows.append((case[0], f"skipped: {exc}"))
    return rows


if __name__ == "__main__":
    for label, value in run():
        print(f"  {label:<70} {value}")
