"""Teach mode (issue #7): thinning takes, capturing poses and keys, and saving a show that plays them back.

References are independent of `controller.live.teach`: `np.interp` through the kept keys, a recursive
Ramer-Douglas-Peucker written out here, and the saved file read back by `load_show` and sampled by
`Show.sample` at the control rate.
"""

from __future__ import annotations

import math
import shutil
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.cli import main
from controller.show import load_show
from controller.live.teach import BALANCE_MIN_SAMPLES, DEG_DECIMALS, TeachBook, thin_take
from kinematics import ConfigError, load_rig

from ..kinematics.rigs import CONFIGS

FAST = settings(max_examples=60, deadline=None)
ROUND_DEG = 0.5 * 10.0 ** -DEG_DECIMALS  # what writing 0.01 deg may move a value
WHEN = datetime(2025, 3, 14, 19, 30, tzinfo=timezone(timedelta(hours=1)))


@pytest.fixture
def folder(tmp_path):
    """rigs/ and shows/ side by side, as in configs/, so a saved show says `rig: ../rigs/NAME.yaml`."""
    (tmp_path / "rigs").mkdir()
    (tmp_path / "shows").mkdir()
    for name in ("arm3", "hero"):
        shutil.copy(CONFIGS / "rigs" / f"{name}.yaml", tmp_path / "rigs")
    return tmp_path


def rig_in(folder, name):
    return load_rig(folder / "rigs" / f"{name}.yaml")


def angles_of(rig, degrees: dict[str, float]) -> np.ndarray:
    """(J,) radians with the named joints set and the rest 0."""
    out = np.zeros(rig.n_joints)
    for joint, deg in degrees.items():
        out[rig.joint_index(joint)] = math.radians(deg)
    return out


# --- thin_take ------------------------------------------------------------------------------

def lerp_error_deg(t, angles, keys) -> np.ndarray:
    """(J,) worst distance, degrees, of every sample from np.interp through that joint's kept keys."""
    return np.array([np.max(np.abs(np.interp(t, t[k], angles[k, j]) - angles[:, j]))
                     for j, k in enumerate(keys)]) * 180 / math.pi


def rdp_reference(t, v, tol_rad, lo=0, hi=None) -> list[int]:
    """Classic recursive RDP, vertical distance, first sample at the worst error."""
    hi = v.size - 1 if hi is None else hi
    if hi - lo < 2:
        return [lo, hi] if hi > lo else [lo]
    inside = np.arange(lo + 1, hi)
    chord = v[lo] + (v[hi] - v[lo]) * ((t[inside] - t[lo]) / (t[hi] - t[lo]))
    err = np.abs(v[inside] - chord)
    worst = int(np.argmax(err))
    if err[worst] <= tol_rad:
        return [lo, hi]
    split = lo + 1 + worst
    return rdp_reference(t, v, tol_rad, lo, split)[:-1] + rdp_reference(t, v, tol_rad, split, hi)


def random_take(rng, n, n_joints, kind):
    """A take like a hand-moved puppet's: smooth sines, the same with sensor noise, or holds and jumps."""
    t = np.cumsum(rng.uniform(0.005, 0.015, n))  # jittered 100 Hz: thinning must use the real times
    freq = rng.uniform(0.1, 3, (1, n_joints))
    deg = rng.uniform(1, 60, (1, n_joints)) * np.sin(2 * np.pi * freq * t[:, None] + rng.uniform(0, 6, (1, n_joints)))
    if kind == "noisy":
        deg = deg + rng.normal(0, 0.3, deg.shape)
    elif kind == "steps":
        deg = np.round(deg / 10) * 10
    return t, np.radians(deg)


def test_thin_take_by_hand():
    t = np.arange(5.0)
    tri, bump = np.radians([0, 1, 2, 1, 0]), np.radians([0, 0, 0.3, 0, 0])
    line = np.radians([3, 2, 1, 0, -1])
    keys = thin_take(t, np.column_stack([tri, bump, line]), tol_deg=0.2)
    assert [k.tolist() for k in keys] == [[0, 2, 4], [0, 2, 4], [0, 4]]
    # The bump's halves: sample 1 is 0.15 deg off the chord from 0 to 0.3, over a 0.1 tolerance.
    assert thin_take(t, bump[:, None], 0.1)[0].tolist() == [0, 1, 2, 3, 4]
    assert thin_take(t, bump[:, None], 0.3)[0].tolist() == [0, 4]  # exactly at the tolerance is inside it
    assert [k.tolist() for k in thin_take([0.5], [[1.0, 2.0]], 0.1)] == [[0], [0]]


def test_thin_take_uses_sample_times_not_indices():
    t = np.array([0.0, 0.1, 1.0])  # on a straight line in time, though not in sample index
    assert thin_take(t, np.radians([[0.0], [1.0], [10.0]]), 1e-6)[0].tolist() == [0, 2]


@FAST
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, BALANCE_MIN_SAMPLES) | st.integers(1000, 3000),
       n_joints=st.integers(1, 3), kind=st.sampled_from(["smooth", "noisy", "steps"]), tol_deg=st.floats(0, 3))
def test_thin_take_stays_within_tolerance_and_is_rdp(seed, n, n_joints, kind, tol_deg):
    t, angles = random_take(np.random.default_rng(seed), n, n_joints, kind)
    keys = thin_take(t, angles, tol_deg)
    assert len(keys) == n_joints
    for k in keys:
        assert k[0] == 0 and k[-1] == n - 1 and np.all(np.diff(k) > 0)
    assert np.all(lerp_error_deg(t, angles, keys) <= tol_deg + 1e-9)
    if n <= BALANCE_MIN_SAMPLES:  # longer takes get extra middle cuts, checked below
        for j, k in enumerate(keys):
            assert k.tolist() == rdp_reference(t, angles[:, j], math.radians(tol_deg))


def test_a_long_periodic_take_costs_few_keys_more_than_rdp():
    # A wave: RDP peels it a few samples per split, the case the middle cuts are there for.
    t = np.arange(8000) / 100.0
    deg = 60 * np.sin(2 * np.pi * 0.2 * t + 1.0)
    for tol in (0.1, 0.5, 2.0):
        keys = thin_take(t, np.radians(deg)[:, None], tol)[0]
        exact = rdp_reference(t, np.radians(deg), math.radians(tol))
        assert keys.size <= 1.05 * len(exact)
        assert lerp_error_deg(t, np.radians(deg)[:, None], [keys])[0] <= tol + 1e-9


def test_ten_minute_take_thins_without_recursion():
    rng = np.random.default_rng(7)
    t = np.arange(60_000) / 100.0
    deg = 40 * np.sin(2 * np.pi * np.array([0.2, 0.45]) * t[:, None]) + rng.normal(0, 0.1, (t.size, 2))
    keys = thin_take(t, np.radians(deg), 0.5)
    assert np.all(lerp_error_deg(t, np.radians(deg), keys) <= 0.5 + 1e-9)
    assert all(k.size < t.size / 5 for k in keys)


def test_thin_take_refuses_bad_takes():
    with pytest.raises(ValueError, match="times must increase"):
        thin_take([0.0, 0.1, 0.1], np.zeros((3, 1)), 0.5)
    with pytest.raises(ValueError, match=r"expected \(N, J\) = \(2, J\)"):
        thin_take([0.0, 0.1], np.zeros((3, 1)), 0.5)
    with pytest.raises(ValueError, match="tol_deg"):
        thin_take([0.0, 0.1], np.zeros((2, 1)), -1)
    with pytest.raises(ValueError, match="finite"):
        thin_take([0.0, 0.1], [[0.0], [np.nan]], 0.5)


# --- TeachBook: captures saved and played back -----------------------------------------------

def test_captured_pose_and_keys_play_back(folder):
    rig = rig_in(folder, "arm3")
    book = TeachBook.new(rig, "taught")
    up = angles_of(rig, {"shoulder": 35.123456, "elbow": 94.99, "wrist": -20})
    book.capture_pose("up", up, joints=["shoulder", "elbow"])
    keyed = {0.0: {"shoulder": 0, "elbow": 10, "wrist": 5}, 1.0: {"shoulder": 30.004, "elbow": 60, "wrist": -5},
             2.5: {"shoulder": -45.5, "elbow": 120.25, "wrist": 140}}
    for t, degrees in keyed.items():
        book.capture_key(t, angles_of(rig, degrees))
    book.capture_key(1.0004, angles_of(rig, {"shoulder": 40}), joints=["shoulder"])  # within 1 ms: replaces
    want = {joint: {t: degrees[joint] for t, degrees in keyed.items()} for joint in rig.joint_names}
    want["shoulder"] = {0.0: 0, 1.0004: 40, 2.5: -45.5}
    path = folder / "shows" / "taught.yaml"
    book.save(path, now=WHEN)

    text = path.read_text()
    assert text.startswith("# recorded by puppetrig teach on 2025-03-14T19:30:00+01:00\n")
    assert "\nrig: ../rigs/arm3.yaml\n" in text
    show = load_show(path)  # its own rig: line, resolved from the file's folder
    assert show.name == "taught" and show.rig.name == "arm3" and not show.loop
    np.testing.assert_allclose(np.degrees(show.poses["up"][:2]), [35.123456, 94.99], atol=ROUND_DEG + 1e-9)
    assert np.isnan(show.poses["up"][2])  # the wrist was not chosen
    ticks = np.arange(0, 2.5 + 1e-9, rig.dt)
    for j, joint in enumerate(rig.joint_names):
        times, degrees = zip(*want[joint].items())
        np.testing.assert_array_equal(show.tracks[j].times, times)
        np.testing.assert_allclose(np.degrees(show.sample(times)[:, j]), degrees, atol=ROUND_DEG + 1e-9)
        # Linear between captured keys, at every control tick.
        np.testing.assert_allclose(np.degrees(show.sample(ticks)[:, j]), np.interp(ticks, times, degrees),
                                   atol=ROUND_DEG + 1e-9)
    assert main(["play", str(path), "--backend", "dry", "--fast", "--quiet"]) == 0


def hero_take(rig, rng, start_s, n):
    """A smooth, noisy take on three hero joints, in range, sampled at the control rate from `start_s`."""
    joints = ["neck_pan", "jaw", "elbow_r"]
    t = start_s + np.arange(n) * rig.dt
    angles = np.zeros((n, rig.n_joints))
    for j in (rig.joint_index(name) for name in joints):
        mid, half = (rig.lower[j] + rig.upper[j]) / 2, (rig.upper[j] - rig.lower[j]) / 2
        wave = np.sin(2 * np.pi * rng.uniform(0.2, 0.8) * t) * np.cos(2 * np.pi * rng.uniform(0.05, 0.3) * t)
        angles[:, j] = mid + 0.8 * half * wave + rng.normal(0, math.radians(0.05), n)
    return joints, t, angles


def test_take_plays_back_within_tolerance(folder):
    rig = rig_in(folder, "hero")
    joints, t, angles = hero_take(rig, np.random.default_rng(3), start_s=2.0, n=600)
    book = TeachBook.new(rig, "take")
    for key_t in (0.5, 3.0, 9.0):  # before, inside and after the take's 2..7.99 s
        book.capture_key(key_t, angles_of(rig, {"jaw": 20}), joints=["jaw"])
    counts = book.add_take(t, angles, joints, tol_deg=0.5)
    path = folder / "shows" / "take.yaml"
    book.save(path, now=WHEN)

    show = load_show(path)
    cols = [rig.joint_index(name) for name in joints]
    err = np.abs(np.degrees(show.sample(t)[:, cols] - angles[:, cols]))
    assert err.max() <= 0.5 + 1e-9  # the show as saved, rounding included
    assert all(2 <= n < len(t) / 4 for n in counts.values()), counts
    jaw = show.tracks[rig.joint_index("jaw")]
    assert jaw.times[0] == 0.5 and jaw.times[-1] == 9.0 and 3.0 not in jaw.times
    np.testing.assert_allclose(np.degrees(show.sample([0.5, 9.0])[:, rig.joint_index("jaw")]), 20)
    untouched = [j for j in range(rig.n_joints) if j not in cols]
    assert not show.sample(t)[:, untouched].any()
    assert main(["play", str(path), "--backend", "dry", "--fast", "--quiet"]) == 0


def test_a_second_take_replaces_only_its_own_span(folder):
    rig = rig_in(folder, "hero")
    rng = np.random.default_rng(5)
    joints, t1, a1 = hero_take(rig, rng, start_s=0.0, n=400)
    _, t2, a2 = hero_take(rig, rng, start_s=2.0, n=100)
    book = TeachBook.new(rig, "takes")
    book.add_take(t1, a1, joints, tol_deg=0.3)
    book.add_take(t2, a2, ["neck_pan"], tol_deg=0.3)
    show = book.save(folder / "shows" / "takes.yaml", now=WHEN)
    pan, jaw = rig.joint_index("neck_pan"), rig.joint_index("jaw")
    assert np.abs(np.degrees(show.sample(t2)[:, pan] - a2[:, pan])).max() <= 0.3 + 1e-9
    assert np.abs(np.degrees(show.sample(t1)[:, jaw] - a1[:, jaw])).max() <= 0.3 + 1e-9
    # Inside the second take's span (and 1 ms either side) only its keys; outside it the first take's.
    inside = (show.tracks[pan].times >= 2.0 - 1e-3) & (show.tracks[pan].times <= t2[-1] + 1e-3)
    assert np.isin(show.tracks[pan].times[inside], np.round(t2, 6)).all()
    outside = show.tracks[pan].times[~inside]
    assert np.isin(outside, np.round(t1, 6)).all() and (outside < 2).any() and (outside > t2[-1]).any()


def test_save_keeps_a_backup_and_a_failed_save_writes_nothing(folder):
    rig = rig_in(folder, "arm3")
    path = folder / "shows" / "taught.yaml"
    book = TeachBook.new(rig, "taught")
    book.capture_key(0.0, angles_of(rig, {"shoulder": 10}))
    book.save(path, now=WHEN)
    first = path.read_text()
    assert not (folder / "shows" / "taught.yaml.bak").exists()  # nothing to keep yet
    book = TeachBook.from_show(path)  # as the desk reopens it
    book.capture_key(1.0, angles_of(rig, {"shoulder": 20}))
    book.save(path, now=WHEN + timedelta(minutes=5))
    second = path.read_text()
    assert second != first and (folder / "shows" / "taught.yaml.bak").read_text() == first
    assert second.count("recorded by puppetrig teach") == 1 and "on 2025-03-14T19:35:00+01:00" in second

    book.capture_key(2.0, angles_of(rig, {"shoulder": 100}), joints=["shoulder"])  # range is -90..90
    with pytest.raises(ConfigError) as info:
        book.save(path, now=WHEN)
    assert len(info.value.problems) == 1
    line = info.value.problems[0]
    assert "\n" not in line and line.startswith("taught.yaml: tracks.shoulder.keys[2]: 100 deg is outside")
    assert "nothing saved" in line
    assert path.read_text() == second and (folder / "shows" / "taught.yaml.bak").read_text() == first
    assert sorted(p.name for p in (folder / "shows").iterdir()) == ["taught.yaml", "taught.yaml.bak"]


def test_an_out_of_range_pose_is_refused_by_name(folder):
    rig = rig_in(folder, "arm3")
    book = TeachBook.new(rig)
    book.capture_pose("reach", angles_of(rig, {"elbow": -30}), joints=["elbow"])
    with pytest.raises(ConfigError, match=r"^new\.yaml: poses\.reach\.elbow: -30 deg is outside"):
        book.save(folder / "shows" / "new.yaml")
    assert not (folder / "shows" / "new.yaml").exists()


def test_a_take_pushed_past_its_range_is_reported_once_per_track(folder):
    rig = rig_in(folder, "hero")
    t = np.arange(300) * rig.dt
    angles = np.zeros((t.size, rig.n_joints))
    angles[:, rig.joint_index("jaw")] = np.radians(17.5 + 25 * np.sin(2 * np.pi * t))  # range 0..35
    angles[:, rig.joint_index("lids")] = np.radians(30 + 50 * np.sin(2 * np.pi * t))  # range -5..70
    book = TeachBook.new(rig, "past")
    book.add_take(t, angles, ["jaw", "lids"], tol_deg=0.5)
    with pytest.raises(ConfigError) as info:
        book.save(folder / "shows" / "past.yaml")
    lines = info.value.problems
    assert len(lines) == 2 and all("\n" not in line for line in lines)
    assert lines[0].startswith("past.yaml: tracks.jaw.keys[") and "outside jaw's range 0..35" in lines[0]
    assert lines[1].startswith("past.yaml: tracks.lids.keys[") and " more in tracks.lids)" in lines[1]


# --- TeachBook from an existing show ----------------------------------------------------------

@pytest.mark.parametrize("name", ["wave", "conversation", "bow"])
def test_existing_shows_save_as_they_play(tmp_path, name):
    source = CONFIGS / "shows" / f"{name}.yaml"
    original = load_show(source)
    path = tmp_path / f"{name}.yaml"
    TeachBook.from_show(source).save(path, now=WHEN)
    saved = load_show(path)
    assert (saved.name, saved.loop, saved.rig.path) == (original.name, original.loop, original.rig.path)
    assert saved.poses.keys() == original.poses.keys()
    for pose in original.poses:
        np.testing.assert_array_equal(saved.poses[pose], original.poses[pose])
    ticks = np.arange(0, original.duration + 0.5, original.rig.dt)
    np.testing.assert_allclose(saved.sample(ticks), original.sample(ticks), atol=1e-12)
    comment = source.read_text().splitlines()[0]
    assert path.read_text().splitlines()[1] == comment  # the puppeteer's own header stays under ours


def test_a_take_over_a_keyframe_leaves_the_other_joints_as_they_were(tmp_path):
    source = CONFIGS / "shows" / "wave.yaml"  # keyframe at 5.0 s: pose `up` keys shoulder and elbow
    original = load_show(source)
    rig = original.rig
    t = np.arange(450, 551) * rig.dt
    angles = np.zeros((t.size, rig.n_joints))
    angles[:, rig.joint_index("shoulder")] = np.radians(35 + 10 * np.sin(2 * np.pi * (t - 4.5)))
    book = TeachBook.from_show(source)
    book.add_take(t, angles, ["shoulder"], tol_deg=0.2)
    saved = book.save(tmp_path / "wave.yaml", now=WHEN)
    ticks = np.arange(0, original.duration + 0.5, rig.dt)
    others = [rig.joint_index("elbow"), rig.joint_index("wrist")]
    np.testing.assert_allclose(saved.sample(ticks)[:, others], original.sample(ticks)[:, others], atol=1e-12)
    shoulder = rig.joint_index("shoulder")
    assert np.abs(np.degrees(saved.sample(t)[:, shoulder] - angles[:, shoulder])).max() <= 0.2 + 1e-9
    text = (tmp_path / "wave.yaml").read_text()
    assert "  - {t: 6.5, pose: rest}" in text and "pose: up" not in text  # only the keyframe in the take went
    assert "  up: {shoulder: 35, elbow: 95}" in text


def test_handles_beside_a_captured_key_are_refit(tmp_path, folder):
    path = folder / "shows" / "handles.yaml"
    path.write_text("name: handles\nrig: ../rigs/arm3.yaml\ntracks:\n  shoulder:\n    keys:\n"
                    "      - {t: 0, deg: 0, out: [1.5, 6]}\n      - {t: 2, deg: 10, in: [-0.5, -2]}\n      - [3, 0]\n")
    book = TeachBook.from_show(path)
    book.capture_key(1.0, angles_of(book.rig, {"shoulder": 5}), joints=["shoulder"])
    keys = book.keys("shoulder")
    assert keys[0]["out"] == [1.0, 4.0]  # shrunk into the 1 s left, both components alike
    assert "in" not in keys[2]  # the segment into it is the captured key's linear one now
    show = book.save(path, now=WHEN)
    np.testing.assert_allclose(np.degrees(show.sample([0.0, 1.0, 1.5, 2.0])[:, 0]), [0, 5, 7.5, 10], atol=1e-9)


# --- bad captures ------------------------------------------------------------------------------

def test_bad_captures_are_refused_with_the_fix(folder):
    rig = rig_in(folder, "arm3")
    book = TeachBook.new(rig)
    with pytest.raises(ValueError, match="did you mean 'elbow'"):
        book.capture_key(0.0, np.zeros(3), joints=["elbw"])
    with pytest.raises(ValueError, match=r"expected \(3,\)"):
        book.capture_pose("p", np.zeros(2))
    with pytest.raises(ValueError, match="t_s"):
        book.capture_key(-1.0, np.zeros(3))
    with pytest.raises(ValueError, match=r"expected \(N, 3\)"):
        book.add_take([0.0, 0.01], np.zeros((2, 2)), ["shoulder"], 0.5)
    with pytest.raises(ValueError, match="too fine for the show file"):
        book.add_take([0.0, 0.01], np.zeros((2, 3)), ["shoulder"], 0.004)
    with pytest.raises(ValueError, match="only 'linear'"):
        book.add_take([0.0, 0.01], np.zeros((2, 3)), ["shoulder"], 0.5, interp="cubic")
