"""Rules of the back fill (texturing/photo/fill.py) on synthetic parts whose right answer is known by construction:
front features between one garment are not garments of their own; bare arms beside a shirt are not the shirt."""

import numpy as np

from character_from_photo.texturing.photo import fill as tf
from character_from_photo.texturing.photo.parts import HEAD, PARTS, TORSO

BLUE, RED, WHITE = np.array([0.25, 0.45, 0.7]), np.array([0.8, 0.15, 0.15]), np.array([0.92, 0.92, 0.92])
SHIRT, BELT, TROUSERS = np.array([0.9, 0.9, 0.85]), np.array([0.35, 0.2, 0.1]), np.array([0.1, 0.1, 0.3])
SKIN = np.array([0.55, 0.36, 0.28])


def _runs(colours):
    run, first = np.zeros(len(colours), np.int64), None
    for k, c in enumerate(colours):
        if first is None or not tf.same_garment(c[None], first[None])[0]:
            first = c
            run[k] = run[:k].max() + 1 if k else 0
        else:
            run[k] = run[k - 1]
    return run


def _drop(colours, top_open=False):
    out = np.array(colours, dtype=np.float64)
    valid = np.ones(len(out), bool)
    tf._drop_inserts(out, _runs(out), valid, top_open)
    return out


def test_letters_of_two_colours_between_one_garment_take_the_garment():
    """A jersey: blue, then red and white letters (8 cm together), then blue again: the letters are a front feature."""
    out = _drop([BLUE] * 5 + [RED] * 2 + [WHITE] * 2 + [BLUE] * 5)
    assert tf.same_garment(out[5:9], np.broadcast_to(BLUE, (4, 3))).all(), out[5:9]


def test_a_belt_between_shirt_and_trousers_stays():
    colours = [TROUSERS] * 5 + [BELT] + [SHIRT] * 5
    assert np.allclose(_drop(colours), colours)


def test_a_band_longer_than_a_front_feature_stays():
    n = int(np.ceil(tf.INSERT_MAX_M / tf.BIN_M)) + 1
    colours = [BLUE] * 4 + [RED] * n + [BLUE] * 4
    assert np.allclose(_drop(colours), colours)


def _cylinder(n_rings=30, n_around=48, radius=0.15, height=0.6, depth=3.0):
    """A torso-like cylinder in the camera frame (camera at the origin, the part's axis upright at ``depth``), a
    small head-like ring facing the camera above it and an arm-like ring beside it: (verts, parts, axes, normals,
    azimuths)."""
    from character_from_photo.texturing.photo.parts import PART_INDEX

    a = np.linspace(-np.pi, np.pi, n_around, endpoint=False)
    y = np.linspace(0.0, height, n_rings)
    A, Y = np.meshgrid(a, y)
    torso = np.stack([radius * np.sin(A.ravel()), -Y.ravel(), depth - radius * np.cos(A.ravel())], 1)
    normals = np.stack([np.sin(A.ravel()), np.zeros(A.size), -np.cos(A.ravel())], 1)
    az = np.degrees(np.abs(A.ravel()))                  # 0: facing the camera, 180: facing away
    ring = a[::4]
    head = np.stack([0.05 * np.sin(ring), np.full(len(ring), -height - 0.15), depth - 0.1 + 0 * ring], 1)
    arm = np.stack([np.full(len(ring), radius + 0.06), np.linspace(-0.1, -0.4, len(ring)), np.full(len(ring), depth - 0.05)], 1)
    verts = np.concatenate([torso, head, arm])
    parts = np.concatenate([np.full(len(torso), TORSO), np.full(len(head), HEAD),
                            np.full(len(arm), PART_INDEX["upperarm.L"])])
    axes = np.zeros((len(PARTS), 2, 3))
    axes[:] = [[0.0, 0.0, depth], [0.0, -height, depth]]
    axes[HEAD] = [[0.0, -height - 0.1, depth], [0.0, -height - 0.3, depth]]
    nrm = np.concatenate([normals, np.tile([0.0, 0.0, -1.0], (len(head) + len(arm), 1))])
    return verts, parts, axes, nrm, np.concatenate([az, np.zeros(len(head) + len(arm))])


CAMEL = np.array([0.55, 0.40, 0.22])   # a skin-toned coat: the same garment as the skin by ``same_garment``'s hue


def test_bare_arms_beside_a_shirt_are_not_its_side_colour():
    """The photo shows a blue shirt's front and, at its sides, the bare arms hanging beside it (skin, the face's
    colour): the shirt's back is the shirt, not skin. The controls: a bare torso (skin at its front too) keeps skin;
    a camel coat open over a blue top (its sides and sleeves camel, one garment with the skin by ``same_garment`` but
    not of its very hue) is camel at the back."""
    verts, parts, axes, normals, az = _cylinder()
    seen = az < 85
    torso = parts == TORSO
    arm = ~torso & (parts != HEAD)
    for front, sides, want in ((BLUE, SKIN, BLUE), (SKIN, SKIN, SKIN), (BLUE, CAMEL, CAMEL)):
        colours = np.where((torso & (az < 40))[:, None], front, sides)
        colours[parts == HEAD] = SKIN
        colours[arm] = sides
        dom = tf.dominant_colours(verts, parts, axes, colours, seen, normals)[0]
        back = torso & (az > 120)
        got = np.median(dom[back], axis=0)
        assert np.linalg.norm(got - want) < 0.1, (front, sides, got)


def test_a_face_beside_a_hand_is_not_the_hand_by_its_colour():
    """The photo's hand a little beyond the fitted hand is found by its colour on a shirt (the hand's skin on the
    shirt's blue), but not on a face, which is skin too (``texture_visibility.SHARED_FRAC``): there the colour
    cannot tell the hand from what is behind it, and the face keeps its photo colours."""
    from character_from_photo.texturing.photo import visibility as tv
    from character_from_photo.texturing.photo.parts import PART_INDEX

    hand = PART_INDEX["hand.R"]
    H = W = 64
    for behind, behind_colour, flagged in ((TORSO, BLUE, True), (HEAD, SKIN, False)):
        owner = np.full((H, W), behind, np.int64)
        owner[:, 40:] = -1                          # background on the right
        owner[20:40, 10:20] = hand                  # the fitted hand, in front
        zbuf = np.where(owner == hand, 1.0, 2.0).astype(np.float32)
        zbuf[owner < 0] = np.inf
        photo = np.tile(behind_colour, (H, W, 1)).astype(np.float64)
        if behind == HEAD:                          # long dark hair around a face (the head's median is the hair)
            photo[:, :40] = np.array([0.1, 0.08, 0.07])
            photo[16:48, 18:36] = SKIN
        photo[20:40, 8:24] = SKIN                   # the photo's hand, wider than the fitted one
        colours = tv.part_colours(photo, owner)
        bits = tv.occluder_coloured(photo, zbuf, owner, 8.0, colours)
        beyond = (bits[20:40, 20:24] >> hand) & 1   # the photo's hand beside the fitted hand
        face = (bits[16:48, 24:30] >> hand) & 1     # the part behind, in its own colour, beside the hand
        if flagged:
            assert beyond.all(), "the photo's hand beyond the fitted one is not found by its colour on the shirt"
            assert not face.any()
        else:
            assert not beyond.any() and not face.any(), "a face beside a hand is taken for the hand"
