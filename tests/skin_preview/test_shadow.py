"""The floor shadow (skin_preview.shadow), against hand-worked projections."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skin_preview.shadow import STRENGTH, FloorShadow


def column(height=0.5, n=200):
    """Vertices of a thin vertical post from the floor (z = 0) up to ``height`` at x = y = 0."""
    z = np.linspace(0.0, height, n)
    return np.stack([np.zeros(n), np.zeros(n), z], axis=1)


def texel_centres(shadow: FloorShadow):
    """World x (cols,) and y (rows,) of the texel centres: column 0 at -x, row 0 at +y."""
    x = shadow.centre[0] - shadow.half[0] + (np.arange(shadow.cols) + 0.5) * 2 * shadow.half[0] / shadow.cols
    y = shadow.centre[1] + shadow.half[1] - (np.arange(shadow.rows) + 0.5) * 2 * shadow.half[1] / shadow.rows
    return x, y


def test_a_post_under_a_45_degree_light_casts_its_height_along_the_floor():
    post = column()
    toward = np.array([math.sqrt(0.5), 0.0, math.sqrt(0.5)])  # the light up and toward +x: the shadow falls to -x
    shadow = FloorShadow(post, toward, 0.0, (0.6, 0.6, 0.6), texel_m=0.005, softness_m=0.005)
    mask = shadow.mask(post)
    x, y = texel_centres(shadow)
    dark = mask > 0.2  # a thin post: its blurred shadow is faint
    assert x[dark.any(axis=0)].min() == pytest.approx(-0.5, abs=0.02)  # the post's top lands 0.5 m away
    assert x[dark.any(axis=0)].max() == pytest.approx(0.0, abs=0.02)
    assert np.abs(y[dark.any(axis=1)]).max() < 0.02  # a line along x, on y = 0
    assert mask[0].max() == mask[-1].max() == 0.0 and mask[:, 0].max() == mask[:, -1].max() == 0.0


def test_the_texture_is_the_floor_colour_darkened_by_the_mask_and_the_edges_are_the_floor():
    post = column()
    shadow = FloorShadow(post, np.array([0.3, 0.2, 0.9]), 0.0, (0.6, 0.5, 0.4), texel_m=0.01, softness_m=0.02)
    image, mask = shadow.image(post), shadow.mask(post)
    assert image.shape == (shadow.rows, shadow.cols, 3) and image.dtype == np.uint8
    np.testing.assert_allclose(image[..., 0], np.round(255 * 0.6 * (1 - STRENGTH * mask)), atol=1)
    assert np.all(image[0] == np.round(255 * np.array([0.6, 0.5, 0.4])).astype(np.uint8))  # no seam at the edge
    assert 0.0 < mask.max() <= 1.0


def test_a_softer_shadow_spreads_wider_and_a_light_below_the_floor_is_refused():
    post = column()
    toward = np.array([0.0, 0.0, 1.0])
    sharp = FloorShadow(post, toward, 0.0, (0.5,) * 3, texel_m=0.005, softness_m=0.005)
    soft = FloorShadow(post, toward, 0.0, (0.5,) * 3, texel_m=0.005, softness_m=0.03)
    width = [np.count_nonzero(s.mask(post).max(axis=0) > 0.01) * 2 * s.half[0] / s.cols for s in (sharp, soft)]
    assert width[1] > 2.5 * width[0]
    with pytest.raises(ValueError, match="above the floor"):
        FloorShadow(post, np.array([1.0, 0.0, -0.2]), 0.0, (0.5,) * 3, texel_m=0.01, softness_m=0.01)
