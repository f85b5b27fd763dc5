"""The self-check's tuned numbers, in one place: what counts as far, stretched, torn or a spike, the silhouette
raster, how vertices are named for their parts, and the grade limits of every check.

Plain module constants; ``quality`` imports them by name (``from .tuning import LIMITS, ...``), so
``quality.LIMITS``, ``quality.FAR_M`` etc. still work. Each value's note says what it controls and where it was
measured; "chosen by hand" says so where nothing more is known. Commit ids name where a value came in: 2a0e556
(the self-check, with tools/contact_sheet.py) and 7447965 (limits tuned on the contact sheets).

Not here (not tuned): the verdict names, the landmark → joint and joint → part tables, the half of the width
limit's excess on each side of the skeleton, report rounding, division-by-zero guards (1e-6, 1e-9, 1e-12),
pixel centres (0.5) and the chunk size of ``distance_to_segments`` (memory only, results identical).
"""

FAR_M = 0.30            # "far from every bone" (issue 16's gate counts these)
STRETCH_RATIO = 3.0     # a rest edge this many times its photo-pose length is stretched …
STRETCH_MIN_M = 0.03    # … when it is also at least this long
LONG_EDGE_M = 0.15      # an edge this long in the rest pose tears the surface
EDGE_PERCENTILE = 99.9  # the rest edges' percentile graded as ``edge_p999_m``; chosen by hand (dd9c1df)
SPIKE_M = 0.05          # a vertex this far out of its one-ring …
SPIKE_FACTOR = 4.0      # … and this many times farther than in the photo pose, is a spike
SPIKE_ANY_M = 0.15      # this far out of its one-ring, a vertex is a spike whatever the photo pose shows (7447965)
RENDER_SIDE = 384       # long side of the silhouette raster; chosen by hand
# a vertex keeps its dominant bone's part unless in the photo pose it is farther from that bone than
# OWN_RATIO × (the nearest bone's distance) + OWN_SLACK_M, and not farther than OWN_FAR_M from every bone (7447965)
OWN_RATIO = 1.5
OWN_SLACK_M = 0.05
OWN_FAR_M = 0.15
VISIBLE_MIN = 0.5       # landmarks with at least this visibility are named in the per-part fit residuals; by hand

# name: (direction, good limit, usable limit). "max": value ≤ limit passes; "min": value ≥ limit passes.
LIMITS = {
    "far_pct": ("max", 0.5, 2.0),
    "max_bone_distance_m": ("max", 0.45, 1.0),
    "edge_p999_m": ("max", 0.08, 0.20),
    "long_edges": ("max", 10, 150),
    "max_edge_m": ("max", 0.15, 0.30),
    "stretched_pct": ("max", 0.3, 2.0),
    "spikes": ("max", 5, 100),
    "spike_height_m": ("max", 0.10, 0.30),
    "width_ratio": ("max", 1.35, 1.6),
    "silhouette_iou": ("min", 0.85, 0.6),
    "landmark_error_pct": ("max", 4.0, 8.0),
    "worst_landmark_pct": ("max", 6.0, 12.0),
    "fit_reproj_pct": ("max", 3.0, 6.0),
    "seen_pct": ("min", 20.0, 10.0),
    # The checks of what a person sees that earned a vote: tools/calibrate_verdict.py (best-first, penalty 3, all 15
    # candidate checks) on all 34 photos of ../shared/photos rebuilt at i29, rated by RATINGS.md with the two rows
    # of tools/ratings_i29.md that differ (sith_011 fix-up, tfjs_frisbee reject), features recomputed by this
    # code; the thresholds chosen on all 34, rounded. Held out: leave-one-out 28 of 34 (82 %), 5-fold 28 of 34;
    # no reject called good, no keep called poor (short of the 85 % aim).
    # Rechecked on 34 fresh captures of main 9ff817c (after the texture labelling): the same 28/34 held out, chosen
    # 14.2 and 66.0. Made robust to a misregistered hand (i29c), it does worse held out, for the hands' ΔE is as high
    # on rated keeps (24–42) as on fix-ups: the closest photo colour within the fit's registration error (1.6 % of
    # the height) 20/34 LOO; only faces whose part covers a disc of that radius round them 27/34 LOO, 23/34 5-fold
    # (of 1 px: 25, 24); the hands left out 25/34. Kept as it is.
    "front_colour_de": ("max", 13.9, None),  # a seen part's texture this far (median Lab ΔE) from the photo: fix-up
    # Turned from the camera with no face found (a side or back view both witnesses agree on): reject. Chosen at
    # stop 36 by the same tool, among facing_deg (66.0 before) and this, on the 34 captures of b458a25 and again on
    # fresh ones of 3d0aac7: it took this one (40.7, rounded), between a keep with no face found facing 11° and a
    # reject at 71°. The fit's turn alone put a rated fix-up with its face found at 61° beside rejects at 71°.
    # Held out: LOO 28 → 31 of 34, 5-fold 28 → 30; no reject called good, no keep called poor.
    "facing_unfaced_deg": ("max", None, 41.0),
}
# Checks that warn but do not vote: beyond this (direction, limit) their warning is given, the verdict is left to
# LIMITS. Chosen by hand for what each is meant to catch; tools/calibrate_verdict.py found none of them to raise
# held-out agreement on the rated photos (it may, on a fuller sheet: it is rerun on every check in CALIBRATED).
ADVISORY = {
    "back_colour_pct": ("max", 2.0),      # 2 % of the back in a colour the part's front never shows
    "foreign_colour_pct": ("max", 1.0),   # 1 % of the surface in a colour the person never shows
    # 8 % of the back (the head's hair aside) in a colour its part's front shows less than half as often; by hand
    # between the rated keeps at i29 (0–3 %, and 9.5 % for one whose back patches were called minor) and the back
    # bands and patches seen (a brown block 9 %, a maroon band 10 %, a purple band 11 %, a blue-grey patch 34 %)
    "back_excess_pct": ("max", 8.0),
    # the face's colour shift from the photo, less the body's (ΔE); by hand between the rated keeps (0.7–13.5 at
    # i29, but sith_010 25) and a face 40 % darker and greyer (the test's, 23); icon_028009's hair-capped face: 63
    # (i29c: the cheeks' texture against the photo's face skin, and the unseen sides of the face against the photo's
    # colours below the eyes, were tried for the grey-green face of a rated fix-up: they flagged keeps (up to 64 % and
    # 83 % of their face) and not it (7 %, 0 %), for its fill's colour is the photo's grey scarf and beard, and long
    # hair fills a keep's cheeks; not added)
    "face_colour_de": ("max", 18.0),
    "skin_hue_off_deg": ("max", 25.0),    # outside the 25–75° band skin of any tone falls in under white light
    "legs_split_pct": ("max", 20.0),      # a fifth of the legs' length split where the photo joins them
    "legs_joined_pct": ("max", 20.0),     # … or joined where the photo shows a gap
    "hem_offset_pct": ("max", 8.0),       # the hem 8 % of the height (~14 cm) from the photo's
    # hips/thighs' p95 distance to the bones over the hip joints' width; by hand between the rated keeps (0.44–0.79
    # at i29), the slim-skirt fixture (0.91) and the balloons seen (a coat 1.00, a robe 1.16)
    "hip_bulge": ("max", 0.95),
    "limb_visibility": ("min", 0.7),      # BlazePose's own 0.5 "visible" with margin, averaged over 12 joints
    "leg_extension": ("min", 0.75),       # both legs bent by more than ~80° at the knee: crouching or sitting
    "torso_upright": ("min", 0.5),        # the torso more than 60° from upright: lying or bent double
    "person_height_px": ("min", 300.0),   # under 300 px tall: BlazePose's 256 px crop is upscaled
    "face_found": ("min", 0.5),           # 1 found, 0 not
    "hand_face_dist": ("min", 0.5),  # a hand within half a shoulder width of the nose
    "facing_deg": ("max", 60.0),          # a side view already leaves the front half guessed
}
# The limits were set against the contact sheets of the real photos in ../shared/photos (see the report of
# issue 14): "good" passes issue 16's gates (0.5 % far vertices, 8 cm edges, 1.35× width) and shows no flaw one
# notices; "usable" has flaws one notices but that leave a character (webbing between the feet, a flap of
# coat); "poor" has spikes, sheets blown apart, limbs torn off.

SEEN_DEPTH_M = 0.03     # a front-facing face within this depth of the z-buffer at its centre is seen; by hand
# texture and face checks (appearance.py); by hand, from what a person calls "another colour"
COLOUR_DE = 25.0        # Lab ΔE76 beyond which a back colour matches no seen colour of its part (~ a new hue)
FOREIGN_DE = 25.0       # Lab ΔE76 beyond which a texture colour is nowhere on the person in the photo
MIN_SEEN_FACES = 30     # a part needs this many seen faces to be its own colour reference
# back colour proportions (back_excess_pct); by hand, not tuned on the ratings: colours within 15 ΔE (lightness
# at half weight) are one colour; the back may show a colour twice as often as the front (a front-only print
# shifts the proportions of the rest by less), plus 2 % of the back for stray faces
EXCESS_DE = 15.0
EXCESS_RATIO = 2.0
EXCESS_FLOOR = 0.02
PALETTE_MIN_SHARE = 0.01  # a colour is in a palette when 1 % of it (≥ 3 entries) matches: one stray face is not
PALETTE_SAMPLES = 600   # even subsample of a palette (speed; 1500 changed no value on 5 real photos by 0.01)
SKIN_HUE_DEG = 50.0     # the Lab hue of human skin of every tone under white light (≈ 40–60°)
FACE_DISC = 0.6         # the face's skin sample: a disc of this × the eye–mouth distance round nose–mouth
# garment checks (garment.py); by hand
LEG_APART_FRAC = 0.06   # rows where the legs' centre lines are this share of the height apart are compared
LEG_PROBE_FRAC = 0.5    # the middle half of the space between the legs' centre lines is probed for a gap
MIN_LEG_ROWS = 5        # fewer comparable rows than this: no leg-gap check
