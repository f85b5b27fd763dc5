"""Pose and face-visibility checks: how much of the person the photo really shows, from BlazePose's own answer.

Rows ``(name, value, sentence)`` for ``quality.assess`` to grade:

- ``limb_visibility``: BlazePose's mean visibility of the shoulders, elbows, wrists, hips, knees and ankles; low
  when a limb is hidden by an object, another person or the frame.
- ``facing_deg``: which way the body faces, from the world landmarks' shoulder and hip lines (0° front, 90° side,
  180° back): a side or back view leaves the front guessed.
- ``facing_unfaced_deg``: ``facing_deg`` again, given only when the face mesh did not find the face: the turn is
  then confirmed by a second witness (on the dev photos the face mesh found every face in view, at turns the fit
  read up to 61°), and the front and face were both guessed. The fit's turn alone is noisy between 40° and 75°.
- ``leg_extension``: the straighter leg's hip-to-ankle drop over its length (1 standing, ~0.5 crouching or
  sitting): a folded body un-poses badly.
- ``torso_upright``: the torso's vertical share (1 upright, 0 lying).
- ``person_height_px``: the person's height in photo pixels: a small person gives a blurred texture.
- ``face_found``: 1 when the face mesh found the face, 0 when it did not (the face is then placed from five pose
  points only).
- ``hand_face_dist``: the nearest hand landmark's distance to the nose over the shoulder width: a hand over the
  face paints the hand onto it.
"""

import numpy as np

_LIMBS = (11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28)
_HANDS = (15, 16, 17, 18, 19, 20, 21, 22)


def pose_checks(landmarks2d, visibility, world, fit_numbers, height_px):
    rows = []
    vis = None if visibility is None else np.clip(np.asarray(visibility, dtype=np.float64), 0.0, 1.0)
    src = (fit_numbers or {}).get("face_source")
    faced = src == "face mesh" and vis is not None and vis[0] >= 0.5  # the face mesh found the face in view
    if vis is not None:
        lv = float(vis[list(_LIMBS)].mean())
        low = [i for i in _LIMBS if vis[i] < 0.5]
        rows.append(("limb_visibility", round(lv, 3),
                     f"Pose: the photo hides part of the body ({_names(low) or 'several limbs'} barely visible, "
                     f"mean visibility {lv:.2f}): those parts were guessed. Use a photo with the whole body in "
                     "view and nothing in front of it."))
    if world is not None:
        w = np.asarray(world, dtype=np.float64)
        across = (w[11] - w[12]) + (w[23] - w[24])  # the person's right → left
        facing = float(np.degrees(np.arccos(np.clip(across[0] / max(np.hypot(across[0], across[2]), 1e-9), -1, 1))))
        view = "from behind" if facing > 120 else "from the side"
        if faced:
            rows.append(("facing_deg", round(facing, 1),
                         f"Pose: the photo shows the person {view} (turned {facing:.0f}° from the camera): the far "
                         "side was guessed. Use a photo taken from the front."))
        else:  # one warning: the unfaced row's
            rows.append(("facing_deg", round(facing, 1), None))
            rows.append(("facing_unfaced_deg", round(facing, 1),
                         f"Pose: the photo shows the person {view} (turned {facing:.0f}° from the camera) and no "
                         "face was found: the front and the face were guessed. Use a photo taken from the front."))
        ext = []
        for hip, knee, ankle in ((23, 25, 27), (24, 26, 28)):
            length = np.linalg.norm(w[knee] - w[hip]) + np.linalg.norm(w[ankle] - w[knee])
            ext.append(abs(w[ankle, 1] - w[hip, 1]) / max(length, 1e-9))
        e = float(max(ext))
        rows.append(("leg_extension", round(e, 3),
                     f"Pose: the person crouches or sits (the legs drop only {e * 100:.0f}% of their length): the "
                     "folded hips and thighs do not un-pose cleanly. Use a photo of the person standing."))
        trunk = 0.5 * (w[11] + w[12]) - 0.5 * (w[23] + w[24])
        up = float(abs(trunk[1]) / max(np.linalg.norm(trunk), 1e-9))
        rows.append(("torso_upright", round(up, 3),
                     "Pose: the person is lying or bent far over: use a photo of the person standing upright."))
    if height_px:
        rows.append(("person_height_px", round(float(height_px), 1),
                     f"Photo: the person is only {height_px:.0f} pixels tall: the texture is blurred and the fit "
                     "coarse. Use a larger photo, or one where the person fills more of the frame."))
    if src is not None and vis is not None and vis[0] >= 0.5:
        rows.append(("face_found", 1 if src == "face mesh" else 0,
                     "Face: the face mesh did not find the face, so the face was placed from the pose landmarks "
                     "only. Use a photo where the face is larger, lit and unhidden."))
    if landmarks2d is not None and vis is not None and vis[0] >= 0.5:
        lm = np.asarray(landmarks2d, dtype=np.float64)
        shoulder = max(float(np.linalg.norm(lm[11] - lm[12])), 1.0)
        hands = [i for i in _HANDS if vis[i] >= 0.5]
        if hands:
            d = np.linalg.norm(lm[hands] - lm[0], axis=1) / shoulder
            side = "left" if hands[int(np.argmin(d))] % 2 == 1 else "right"
            rows.append(("hand_face_dist", round(float(d.min()), 3),
                         f"Face: the {side} hand is over or beside the face: it may be painted onto the face or "
                         "hair. Use a photo with the hands away from the face."))
    return rows


_WORDS = {11: "left shoulder", 12: "right shoulder", 13: "left elbow", 14: "right elbow", 15: "left wrist",
          16: "right wrist", 23: "left hip", 24: "right hip", 25: "left knee", 26: "right knee", 27: "left ankle",
          28: "right ankle"}


def _names(ids):
    n = [_WORDS[i] for i in ids][:3]
    return "" if not n else n[0] if len(n) == 1 else ", ".join(n[:-1]) + " and " + n[-1]
