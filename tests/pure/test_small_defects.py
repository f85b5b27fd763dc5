"""Small defects of issue 26, each pinned: a rig's root named "Hips" is the hips (not a thigh), and an explicit
zero tolerance is zero (not the default)."""

import numpy as np

from character_from_photo.inference.checks.quality import body_part
from character_from_photo.texturing.photo.fill import HUE_TOL, same_garment


def test_hips_are_the_hips_and_a_hip_joint_starts_the_thigh():
    assert body_part("Hips") == "hips" and body_part("mixamorig:Hips") == "hips" and body_part("pelvis") == "hips"
    assert body_part("left_hip") == "left thigh" and body_part("upperleg01.R") == "right thigh"


def test_an_explicit_zero_hue_tolerance_is_zero():
    ref = np.array([[0.5, 0.4, 0.3]])
    near = ref + np.array([[0.0, 0.0, 0.3 * HUE_TOL]])  # a hue shift the default tolerance accepts
    assert same_garment(near, ref)[0]
    assert not same_garment(near, ref, hue_tol=0.0)[0]
