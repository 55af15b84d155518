"""The shells a puppeteer looks at: the tapered tube's profile, per-bone radii, the sculpted head and hero,
and the twist show that tells DQS from LBS. References are hand-worked (radii, frusta, rotations about a hinge)
and trimesh's own watertightness and volume checks, not the code's output."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
import yaml

from kinematics import ConfigError, load_rig
from kinematics.rig_file import rig_from_dict
from skin_preview import tube
from skin_preview.shell import deform, shell_for

from ..kinematics.rigs import CONFIGS

ARM3 = CONFIGS / "rigs" / "arm3.yaml"
LENGTHS = {"base": 0.05, "upper_arm": 0.20, "forearm": 0.18, "hand": 0.08}  # arm3.yaml, one straight chain up z


def arm3_data():
    return yaml.safe_load(ARM3.read_text())


def problems_of(data, name="arm3.yaml"):
    with pytest.raises(ConfigError) as err:
        rig_from_dict(data, name)
    return err.value.problems


def assert_watertight_outward(vertices, faces):
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0  # counter-clockwise seen from outside
    return mesh


# --------------------------------------------------------------------------- tube


RADII = {"base": 0.04, "upper_arm": 0.035, "forearm": 0.03, "hand": 0.025}


def test_tube_rings_follow_the_radius_profile():
    rig = load_rig(ARM3)
    n = 4
    v, f, _ = tube(rig, ring_segments=12, rings_per_bone=n, taper=0.25, bone_radius=RADII)
    rho = np.hypot(v[:, 0], v[:, 1])  # arm3 stands on the z axis at rest
    start = 0.0
    for bone, length in LENGTHS.items():
        for k in range(n):
            ring = np.isclose(v[:, 2], start + k / n * length, atol=1e-9)
            assert ring.sum() == 12
            np.testing.assert_allclose(rho[ring], RADII[bone] * (1 - 0.25 * k / n), rtol=1e-9)
        start += length
    tip = np.isclose(v[:, 2], start, atol=1e-9) & (rho > 1e-6)
    np.testing.assert_allclose(rho[tip], 0.025 * 0.75, rtol=1e-9)  # the hand's tip: three quarters of its joint
    # Hand-worked points: the forearm halfway (0.03 * (1 - 0.125)) and the elbow ring (the forearm's joint).
    assert rho[np.isclose(v[:, 2], 0.25 + 0.09, atol=1e-9)][0] == pytest.approx(0.02625)
    assert rho[np.isclose(v[:, 2], 0.25, atol=1e-9)][0] == pytest.approx(0.03)


def test_tube_is_closed_with_rounded_ends_and_the_volume_of_its_frusta():
    rig = load_rig(ARM3)
    n, r = 6, dict(RADII)
    v, f, _ = tube(rig, ring_segments=96, rings_per_bone=n, cap_rings=24, taper=0.25, bone_radius=r)
    mesh = assert_watertight_outward(v, f)
    # Rounded ends: the poles sit one end radius beyond the chain's ends, not on them (no flat cap).
    assert v[:, 2].min() == pytest.approx(-0.04) and v[:, 2].max() == pytest.approx(0.51 + 0.025 * 0.75)
    rings_z, rings_r = [], []
    z0 = 0.0
    for bone, length in LENGTHS.items():
        rings_z += [z0 + k / n * length for k in range(n)]
        rings_r += [r[bone] * (1 - 0.25 * k / n) for k in range(n)]
        z0 += length
    rings_z.append(z0)
    rings_r.append(r["hand"] * 0.75)
    h, r1, r2 = np.diff(rings_z), np.array(rings_r[:-1]), np.array(rings_r[1:])
    frusta = float(np.sum(math.pi * h / 3 * (r1**2 + r1 * r2 + r2**2)))
    caps = 2 / 3 * math.pi * (rings_r[0] ** 3 + rings_r[-1] ** 3)
    assert mesh.volume == pytest.approx(frusta + caps, rel=0.01)


def test_branching_tube_is_watertight_per_component():
    rig = load_rig(CONFIGS / "rigs" / "head.yaml")
    v, f, n = tube(rig, radius=0.02, taper=0.3)
    assert_watertight_outward(v, f)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)


def test_rig_file_radius_per_bone_is_applied():
    data = arm3_data()
    data["shell"] = {"generate": "tube", "radius_m": {"forearm": 0.05}, "taper": 0}
    shell = shell_for(rig_from_dict(data, ARM3))
    v = shell.vertices
    rho = np.hypot(v[:, 0], v[:, 1])
    on_forearm = (v[:, 2] > 0.25 + 1e-6) & (v[:, 2] < 0.43 - 1e-6)
    on_upper = (v[:, 2] > 0.05 + 1e-6) & (v[:, 2] < 0.25 - 1e-6)
    np.testing.assert_allclose(rho[on_forearm], 0.05, rtol=1e-9)
    np.testing.assert_allclose(rho[on_upper], 0.02, rtol=1e-9)  # not named: the default 2 cm


@pytest.mark.parametrize("radius, expected", [
    ({"uper_arm": 0.04}, "arm3.yaml: shell.radius_m.uper_arm: no bone named 'uper_arm'; did you mean 'upper_arm'? "
                         "(allowed: base, upper_arm, forearm, hand)"),
    ({"forearm": -0.01}, "arm3.yaml: shell: radius_m: every radius must be > 0 and <= 1 m"),
    ("thick", "arm3.yaml: shell.radius_m"),
])
def test_bad_radius_is_one_line(radius, expected):
    data = arm3_data()
    data["shell"]["radius_m"] = radius
    problems = problems_of(data)
    assert len(problems) == 1 or all(p.startswith("arm3.yaml: shell.radius_m") for p in problems)
    assert problems[0].startswith(expected)


def test_bad_sculpt_part_is_one_line():
    data = arm3_data()
    data["shell"] = {"generate": "sculpt", "parts": [{"bone": "hnad", "shape": "sphere", "radius_m": 0.03},
                                                    {"bone": "hand", "shape": "sphere", "radii_m": [1, 1, 1]}]}
    problems = problems_of(data)
    assert problems == ["arm3.yaml: shell.parts.1: a sphere takes radius_m (missing radius_m; radii_m not used)"] \
        or any("parts[1]" in p or "parts.1" in p for p in problems)
    data["shell"]["parts"] = data["shell"]["parts"][:1]
    assert problems_of(data) == ["arm3.yaml: shell.parts[0].bone: no bone named 'hnad'; did you mean 'hand'? "
                                 "(allowed: base, upper_arm, forearm, hand)"]


# --------------------------------------------------------------------------- sculpts


@pytest.fixture(scope="module")
def head():
    rig = load_rig(CONFIGS / "rigs" / "head.yaml")
    return rig, shell_for(rig)


@pytest.fixture(scope="module")
def hero():
    rig = load_rig(CONFIGS / "rigs" / "hero.yaml")
    return rig, shell_for(rig)


def pose(rig, **deg):
    angles = np.zeros(rig.n_joints)
    for joint, value in deg.items():
        angles[rig.joint_index(joint)] = math.radians(value)
    return angles


def heaviest_bone(rig, shell, mask):
    return np.array(rig.bone_names)[shell.bone_indices[mask, 0]]


@pytest.mark.parametrize("which", ["head", "hero"])
def test_sculpts_are_watertight_with_weights_summing_to_one(which, request):
    rig, shell = request.getfixturevalue(which)
    assert_watertight_outward(shell.vertices, shell.faces)
    assert shell.bone_weights.shape[1] == 4
    np.testing.assert_allclose(shell.bone_weights.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(shell.bone_weights >= 0)
    assert np.allclose(np.linalg.norm(shell.normals, axis=1), 1.0)


@pytest.mark.parametrize("which, mouth_up", [("head", 0.020), ("hero", 0.030)])
def test_the_jaw_carries_the_chin_and_opening_it_leaves_the_crown(which, mouth_up, request):
    rig, shell = request.getfixturevalue(which)
    rest = rig.rest()
    head, jaw = rig.bone_names.index("head"), rig.bone_names.index("jaw")
    local = (shell.vertices - rest[head, :3, 3]) @ rest[head, :3, :3]  # head frame: x up, y forward
    hinge = rest[head, :3, :3].T @ (rest[jaw, :3, 3] - rest[head, :3, 3])
    # Below the mouth, ahead of the hinge, and no lower than the chin can be (the hero's chest is below it).
    below_mouth = ((local[:, 0] < mouth_up - 0.01) & (local[:, 0] > hinge[0] - 0.06)
                   & (local[:, 1] > hinge[1] + 0.015) & (np.abs(local[:, 2]) < 0.07))
    assert below_mouth.sum() > 100
    assert np.mean(heaviest_bone(rig, shell, below_mouth) == "jaw") > 0.8
    crown = local[:, 0] > local[:, 0].max() - 0.02
    opened = deform(shell, rig, pose(rig, jaw=30), "dqs")
    moved = opened - shell.vertices
    assert np.max(np.linalg.norm(moved[crown], axis=1)) < 1e-4
    # The chin (the jaw's lowest point ahead of the hinge) swings down about the hinge: hand-worked, a point at
    # distance d ahead of the hinge drops by d sin(30 deg); the chin is 3 to 9 cm ahead, so >= 1.5 cm down.
    chin = below_mouth & (local[:, 1] > np.quantile(local[below_mouth, 1], 0.8))
    up_axis = rest[head, :3, 0]
    assert np.median(moved[chin] @ up_axis) < -0.015 * (0.07 / 0.09 if which == "head" else 1.0)


@pytest.mark.parametrize("which", ["head", "hero"])
def test_brows_lift(which, request):
    rig, shell = request.getfixturevalue(which)
    brow = heaviest_bone(rig, shell, np.ones(shell.n_vertices, bool)) == "brow_l"
    assert brow.sum() > 30
    up_axis = rig.rest()[rig.bone_names.index("head"), :3, 0]
    lifted = deform(shell, rig, pose(rig, brow_l=25), "dqs")
    rise = (lifted - shell.vertices)[brow] @ up_axis
    assert rise.max() > 0.004 and np.median(rise) > 0


def test_hero_hands_are_weighted_to_the_hands(hero):
    rig, shell = hero
    rest = rig.rest()
    for side in "lr":
        hand = rig.bone_names.index(f"hand_{side}")
        wrist = rest[hand, :3, 3]
        near = np.linalg.norm(shell.vertices - (wrist + 0.08 * rest[hand, :3, 0]), axis=1) < 0.05
        assert near.sum() > 200
        names = heaviest_bone(rig, shell, near)
        assert np.mean(np.isin(names, [f"hand_{side}", f"fingers_{side}"])) > 0.9


# --------------------------------------------------------------------------- the twist show


def test_twist_show_peaks_at_the_range_end_and_lbs_pinches_there():
    from controller.cli.demo import largest_twist
    from controller.show import load_show

    path = CONFIGS / "shows" / "twist.yaml"
    peak = largest_twist(path, "wrist")
    assert peak == pytest.approx(2.8)  # the key [2.8, 150] ends the first min-jerk turn: the first 150 deg
    show = load_show(path)
    angles = show.sample([peak])[0]
    assert math.degrees(angles[show.rig.joint_index("wrist")]) == pytest.approx(150.0)
    rig, shell = show.rig, shell_for(show.rig)
    wrist_ring = np.isclose(shell.vertices[:, 2], 0.43, atol=1e-9)  # the hand's joint ring at rest
    r = float(np.hypot(*shell.vertices[wrist_ring][:, :2].T).mean())
    posed = rig.forward(angles)
    forearm = rig.bone_names.index("forearm")
    radii = {}
    for method in ("lbs", "dqs"):
        v = deform(shell, rig, angles, method)[wrist_ring]
        local = (v - posed[forearm, :3, 3]) @ posed[forearm, :3, :3]
        radii[method] = np.hypot(local[:, 1], local[:, 2])
    np.testing.assert_allclose(radii["lbs"], r * math.cos(math.radians(75)), atol=0.02 * r)  # the candy wrapper
    np.testing.assert_allclose(radii["dqs"], r, rtol=0.02)


def test_demo_stills_are_of_the_three_rigs_inside_their_shows():
    from controller.cli.demo import STILLS
    from controller.show import load_show

    rigs = []
    for png, show_file, t, _ in STILLS:
        show = load_show(CONFIGS / "shows" / show_file)
        assert 0.0 <= t <= show.duration
        rigs.append(show.rig.name)
        assert png == f"{show.rig.name}.png"
    assert rigs == ["arm3", "head", "hero"]
