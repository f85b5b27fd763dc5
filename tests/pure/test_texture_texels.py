"""The fill between vertices (texturing/photo/texels.py): a step between two garments stays sharp between
vertices 3 cm apart, a gradient within one garment stays a gradient, on the mesh itself and on another mesh of the
same surface (as after decimation). The oracle is the analytic colour of each texel's height (its UV row on a flat
strip), against the real bake (texturing.bake.bake_sampler); the plain vertex-colour bake is the control that blurs."""

import numpy as np
import pytest

from character_from_photo.texturing.photo import fill as tf
from character_from_photo.texturing.photo.parts import TORSO
from character_from_photo.texturing.photo.texels import TexelFill
from character_from_photo.texturing import bake

SIZE = 256
HEIGHT = 0.3            # the strip runs 0..HEIGHT metres up its part's axis
STEP = 0.14             # a band edge (bands are BIN_M wide from 0): trousers below, shirt above
TROUSERS_DARK, TROUSERS_LIGHT = np.array([0.10, 0.08, 0.06]), np.array([0.50, 0.40, 0.30])  # one garment, lit from above
SHIRT = np.array([0.85, 0.85, 0.90])


def _bands():
    centres = (np.arange(int(round(HEIGHT / tf.BIN_M))) + 0.5) * tf.BIN_M
    f = np.clip(centres / STEP, 0, 1)[:, None]
    vals = np.where(centres[:, None] < STEP, (1 - f) * TROUSERS_DARK + f * TROUSERS_LIGHT, SHIRT)
    return tf.Bands({TORSO: (centres, vals)}, SHIRT)


def _truth(s):
    """The colour the bands mean at height s: the trousers' linear drift between band centres, the shirt above."""
    c0 = 0.5 * tf.BIN_M
    last = STEP - c0                                    # the trousers' top band centre
    f = (np.clip(s, c0, last) / STEP)[:, None]
    return np.where(s[:, None] < STEP, (1 - f) * TROUSERS_DARK + f * TROUSERS_LIGHT, SHIRT)


def _strip(rows):
    """A flat strip, x in [0, 0.2] m (5 columns), ``rows`` row heights; UV u = x / 0.2, v = y / HEIGHT."""
    xs = np.linspace(0.0, 0.2, 6)
    X, Y = np.meshgrid(xs, rows)
    verts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], 1)
    nc = len(xs)
    q = np.arange(len(rows) - 1)[:, None] * nc + np.arange(nc - 1)[None]
    q = q.ravel()
    faces = np.concatenate([np.stack([q, q + 1, q + nc], 1), np.stack([q + 1, q + nc + 1, q + nc], 1)])
    uv = np.stack([verts[:, 0] / 0.2, verts[:, 1] / HEIGHT], 1)
    return verts, faces, uv[faces].astype(np.float32)


def _bake(verts, faces, loop_uvs, under):
    # the photo shows nothing: every texel is what is under the sampler
    return bake.bake_sampler(loop_uvs, faces, verts, lambda p, n, f: np.zeros((len(p), 4)), size=SIZE, under=under)


def _errors(res):
    """Per covered texel: its height and its colour's largest channel error in 8-bit steps against ``_truth``."""
    r, c = np.nonzero(res.coverage)
    s = (1.0 - (r + 0.5) / SIZE) * HEIGHT
    got = res.image[r, c, :3].astype(np.float64)
    want = np.round(255 * _truth(s))
    return s, np.abs(got - want).max(axis=1)


@pytest.fixture(scope="module")
def coarse():
    rows = np.arange(0.0, HEIGHT + 1e-9, 0.03)            # 3 cm between rows, like the body's torso
    rows[4] = 0.125                                      # the rows either side of the step 2.5 cm apart
    return _strip(rows)


def test_a_step_between_garments_stays_sharp_between_vertices(coarse):
    verts, faces, loop_uvs = coarse
    bands = _bands()
    parts = np.full(len(verts), TORSO)
    colours = bands(parts, verts[:, 1])
    fill = TexelFill(parts, verts[:, 1], np.ones(len(verts)), colours, bands)
    s, err = _errors(_bake(verts, faces, loop_uvs, fill.on(verts, faces, verts, faces, colours)))
    away = np.abs(s - STEP) > 1.5 * HEIGHT / SIZE        # more than 1.5 texels from the step
    print(f"texels off by more than 2 steps: {(err[away] > 2).sum()} of {away.sum()}")
    assert (err[away] <= 2).all(), f"{(err[away] > 2).sum()} texels off the bands' colour (max {err[away].max()})"
    # the control: the corners' colours interpolated blur the step over the rows either side of it
    _, plain = _errors(_bake(verts, faces, loop_uvs, colours))
    assert (plain[away] > 20).sum() > 0.05 * away.sum(), "the check cannot see a blurred step"


def test_the_texels_of_another_mesh_of_the_surface_look_up_the_same_bands(coarse):
    """As after decimation: the fill measured on a fine strip, looked up on the coarse one through closest points."""
    verts, faces, loop_uvs = coarse
    fine_v, fine_f, _ = _strip(np.linspace(0.0, HEIGHT, 61))
    bands = _bands()
    parts = np.full(len(fine_v), TORSO)
    fine_colours = bands(parts, fine_v[:, 1])
    fill = TexelFill(parts, fine_v[:, 1], np.ones(len(fine_v)), fine_colours, bands)
    colours = bands(np.full(len(verts), TORSO), verts[:, 1])
    under = fill.on(fine_v, fine_f, verts, faces, colours)
    s, err = _errors(_bake(verts, faces, loop_uvs, under))
    away = np.abs(s - STEP) > 1.5 * HEIGHT / SIZE
    assert (err[away] <= 2).all(), f"{(err[away] > 2).sum()} texels off the bands' colour (max {err[away].max()})"
