"""`preview SHOW --strain`: the shell painted by its strain, one texel per triangle (skin_preview.strain_paint)."""

from __future__ import annotations


import numpy as np
import pytest
from PIL import Image

from kinematics import ConfigError, load_rig
from skin_preview.render import RenderOptions, ShellRenderer, View, puppet_forward
from skin_preview.shell import ShellMesh
from skin_preview.strain_paint import StrainPaint, legend_text

from ..kinematics.rigs import CONFIGS
from .cli import run

ARM3 = CONFIGS / "rigs" / "arm3.yaml"
TWIST = CONFIGS / "shows" / "twist.yaml"


def reddish(im):
    im = im.astype(int)
    return (im[..., 0] > im[..., 1] + 60) & (im[..., 0] > im[..., 2] + 60)


def bluish(im):
    im = im.astype(int)
    return (im[..., 2] > im[..., 0] + 60) & (im[..., 2] > im[..., 1] + 60)


def test_each_triangle_has_its_own_texel_and_strain_colour():
    # two triangles of a unit square; the deformation stretches x by 1.3 (red) in one, leaves the other
    vertices = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]], dtype=float)
    faces = np.array([[0, 1, 2], [1, 4, 5]])
    paint = StrainPaint(vertices, faces, limit=1.3)
    assert (paint.rows, paint.cols) == (1, 2)
    np.testing.assert_allclose(paint.texcoords(), [[0.25, 0.5]] * 3 + [[0.75, 0.5]] * 3)
    np.testing.assert_array_equal(paint.corners(np.arange(6)), [0, 1, 2, 1, 4, 5])
    deformed = vertices.copy()
    deformed[4:, 0] = 1 + 1.3  # triangle 1 spans x 1 .. 2.3: stretched 1.3x along x, as long across
    texels = paint.texels(deformed)
    np.testing.assert_array_equal(texels[0, 0], [255, 255, 255])  # as at rest
    np.testing.assert_array_equal(texels[0, 1], [255, 0, 0])      # the limit: full red
    deformed[4:, 0] = 1 + 1 / 1.3**0.5  # compressed to 1/sqrt(1.3): half way to full blue in log
    np.testing.assert_allclose(paint.colors(deformed)[1], [0.5, 0.5, 1.0], atol=1e-12)
    assert legend_text(1.3) == "strain: blue 0.77x  white 1x  red 1.3x"
    with pytest.raises(ValueError, match="> 1"):
        StrainPaint(vertices, faces, limit=1.0)


def strip_shell(rig):
    """A 30 x 30 grid facing the puppet's front: rows across (puppet's right to left) and up."""
    up = np.array([0.0, 0.0, 1.0])
    fwd = puppet_forward(rig) - (puppet_forward(rig) @ up) * up
    fwd /= np.linalg.norm(fwd)
    side = np.cross(up, fwd)  # the puppet's left: the viewer's right, seen from the front
    s, t = np.meshgrid(np.linspace(-0.15, 0.15, 30), np.linspace(0.0, 0.2, 30), indexing="ij")

    def place(a, b):
        return (np.array([0.0, 0.0, 0.1]) + a[..., None] * side + b[..., None] * up).reshape(-1, 3)

    idx = np.arange(900).reshape(30, 30)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    v = place(s, t)
    if np.cross(v[faces[0, 1]] - v[faces[0, 0]], v[faces[0, 2]] - v[faces[0, 0]]) @ fwd < 0:
        faces = faces[:, ::-1]  # counter-clockwise seen from the camera
    shell = ShellMesh(v, faces, np.tile(fwd, (900, 1)), np.zeros((900, 1), int), np.ones((900, 1)))
    # across: stretched 1.5x on the right third (viewer's left), as at rest in the middle, 0.6x on the left third
    g = np.where(s < -0.05, -0.05 + 1.5 * (s + 0.05), np.where(s > 0.05, 0.05 + 0.6 * (s - 0.05), s))
    return shell, place(g, t)


def test_stretched_renders_red_compressed_blue_rest_neutral(gl):
    rig = load_rig(ARM3)
    shell, deformed = strip_shell(rig)
    options = RenderOptions(width=160, height=120, view=View("front"), strain=1.3, shadows=False)
    with ShellRenderer(rig, shell, options, np.concatenate([shell.vertices, deformed])) as renderer:
        strained, rest = renderer.render(deformed), renderer.render(shell.vertices)
    row = strained[60].astype(int)
    red, blue = np.flatnonzero(reddish(row)), np.flatnonzero(bluish(row))
    neutral = np.flatnonzero((np.ptp(row, axis=1) < 12) & (row.min(axis=1) > 120)
                             & (np.abs(row - rest[60].astype(int)).max(axis=1) < 3))  # the shell's white, lit
    assert len(red) > 20 and len(blue) > 5 and len(neutral) > 5
    # the stretch on the viewer's left, the rest pose between, the compression on the right
    on_shell = neutral[(neutral > red.max()) & (neutral < blue.min())]
    assert red.max() < blue.min() and len(on_shell) > 5
    assert red.mean() < on_shell.mean() < blue.mean()
    assert not reddish(rest).any() and not bluish(rest).any()  # at rest nothing is strained


def test_preview_strain_png_sheet_gif_mp4(gl, sweep, tmp_path, capsys):
    for name, extra in (("one.png", ["--at", "0.5"]), ("sheet.png", ["--sheet", "2"]), ("a.gif", ["--fps", "4"]),
                        ("a.mp4", ["--fps", "4"])):
        assert run("preview", sweep, "--strain", "--method", "lbs", "--size", "96x72", *extra,
                   "--out", tmp_path / name) == 0
        assert (tmp_path / name).stat().st_size > 0
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.n_frames == 3
        gif.seek(2)
        last = np.asarray(gif.convert("RGB"))
    one = np.asarray(Image.open(tmp_path / "one.png").convert("RGB"))
    assert bluish(one).sum() > 20 and bluish(last).sum() > 20  # the wrist's LBS pinch at 150 deg
    capsys.readouterr()


def test_strain_saturates_at_the_limit(gl, tmp_path):
    pictures = {}
    for limit in ("1.05", "10"):
        out = tmp_path / f"strain-{limit}.png"
        assert run("preview", TWIST, "--strain", "--max-stretch", limit, "--method", "lbs", "--at", "2.8",
                   "--size", "160x120", "--no-shadows", "--out", out) == 0
        pictures[limit] = np.asarray(Image.open(out).convert("RGB"))
    tight, loose = (reddish(pictures[k]).sum() + bluish(pictures[k]).sum() for k in ("1.05", "10"))
    assert tight > 3 * max(loose, 1)


def test_strain_option_errors_are_one_line(tmp_path):
    for argv, told in ((["--max-stretch", "1.2"], "add --strain"), (["--strain", "--max-stretch", "0.9"], "> 1")):
        with pytest.raises(ConfigError) as err:
            run("preview", TWIST, *argv, "--out", tmp_path / "x.png")
        assert len(err.value.problems) == 1 and told in err.value.problems[0]
    with pytest.raises(ConfigError) as err:
        run("preview", TWIST, "--strain", "--out", tmp_path / "x.npz")
    assert "--strain: a rendering option" in err.value.problems[0]
    assert not list(tmp_path.iterdir())
