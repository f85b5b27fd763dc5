"""The built-in path's tuned numbers, in one place: thresholds, tolerances, weights, iteration counts, fractions and
sizes of the fit, the shape search, the limb refinement, the clothed surface, the garment and the path's warnings.

Plain module constants, grouped by the module that uses them; each module imports the ones it needs by name
(``from .tuning import RETRY_REPROJ_PCT, ...``), so ``fit.RETRY_REPROJ_PCT``, ``surface.WORK_SIDE``,
``garment.SEGMENTS`` etc. still work. Each value's note says what it controls and where it was measured; most were
set by hand while the stage was built and tuned against its tests' rendered people (``tests/pure/test_builtin_*``),
and "chosen by hand" says so where nothing more is known. Commit ids name where a value came in.

Not here (not tuned): facts of the body model and of BlazePose (``fit.LANDMARK_MAP``, ``fit.BONES3D``,
``fit.POSE_GROUPS``, Anny's young-adult age anchor ``fit.ADULT_AGE``, the 33 landmarks), pixel-centre and -edge
offsets (0.5, 1.5), midpoints, the phenotypes' [0, 1] range and its centre 0.5, division-by-zero guards
(1e-9, 1e-12, 1e-15), unit reference weights (1.0) and progress-bar fractions.
"""

# ------------------------------------------------------------------------------------------ fit.py
VIS_FLOOR = 0.05          # landmark visibility floor in the 2D weights (no landmark drops out entirely); by hand
RETRY_REPROJ_PCT = 1.5    # 2D error (% of height) above which the fit is retried with less trust in the 3D landmarks;
                          # by hand, came with the whole-job batch of good and bad photos (f336d6b)
RETRY_3D_FACTOR = 0.3     # the retry's 3D weight, fraction of the first solve's; by hand (f336d6b)
RETRY_GAIN = 0.8          # the retry is kept when it cuts the 2D error to this fraction or less; by hand (f336d6b)
LANDMARK_WEIGHT_FACE = 0.5   # 2D trust of the nose, eyes and ears against the big joints' 1.0; chosen by hand
LANDMARK_WEIGHT_HAND = 0.35  # 2D trust of the pinky, index and thumb landmarks; chosen by hand
LANDMARK_WEIGHT_FOOT = 0.6   # 2D trust of the heels and toes; chosen by hand
BONE_TIP_M = 0.2          # 3D bone directions are compared as tips of bones this long (m): their weight; by hand
LENGTH_WEIGHT = 0.3       # weight of the one overall length ratio (the person's size) in the 3D term; by hand
HINGE_WEIGHT = 3.0        # extra prior on knee and elbow rotation off their hinge axis (option ``hinge``); by hand
WEIGHT_3D = 1.0           # weight of the 3D landmark term against the 2D term's 1.0 (option ``weight_3d``); by hand
POSE_PRIOR = 0.1          # pull of the joint rotations towards the rest pose (option ``pose_prior``); by hand
SHAPE_PRIOR = 0.05        # pull of the fitted phenotypes towards average; chosen by hand
PHENOTYPE_MARGIN = 1e-3   # the start's phenotypes are kept this far inside [0, 1] (least_squares needs them inside)
JACOBIAN_STEP = 1e-6      # forward-difference step of the batched Jacobian; chosen by hand
SOFT_L1_SCALE = 0.02      # soft-L1 loss scale (``f_scale``) of the residuals; chosen by hand
MAX_NFEV = 60             # evaluations of the first solve; chosen by hand
RETRY_MAX_NFEV = 40       # evaluations of the retry with the weaker 3D term; by hand (f336d6b)
MIN_DEPTH_M = 0.3         # a solved root nearer the camera than this (or behind it) is put back …
FALLBACK_DEPTH_M = 3.0    # … at this distance (m); chosen by hand
SILHOUETTE_SIDE = 256.0   # long side (px) of the shape search's raster and of the fit's IoU; chosen by hand
VISIBLE_MIN = 0.5         # a landmark with at least this visibility counts as visible (``n_visible``, ``low``); by hand

# ------------------------------------------------------------------------------------------ anny_eval.py
PAIR_MIN_WEIGHT = 1e-9    # keypoint-regressor × skinning-weight products at or below this are dropped; chosen by hand

# ------------------------------------------------------------------------------------------ shape_search.py
OUTSIDE_PENALTY = 1.5     # body pixels outside the mask count this many times (clothes only add); chosen by hand
# the phenotypes searched, in order, and each one's grid before the refinement; chosen by hand
SILHOUETTE_SEARCH = (("gender", (0.1, 0.5, 0.9)), ("weight", (0.1, 0.3, 0.5, 0.7, 0.9)), ("muscle", (0.2, 0.5, 0.8)))
SEARCH_REFINE_STEPS = (0.1, 0.05)  # steps tried on either side of the best grid value, in turn; chosen by hand
SEARCH_MIN_GAIN = 1e-4    # a candidate must beat the best score by more than this; chosen by hand
SEARCH_THREADS = 4        # at most this many threads score candidates (results identical; faeaaee, bench_builtin)

# ------------------------------------------------------------------------------------------ limb_refine.py
LIMB_MAX_DEG = 25.0       # largest correction of one segment (degrees); chosen by hand
LIMB_LOOSE_M = 0.03       # outward growth above this (m, a loose garment) counts less in the limb's rotation; by hand
LIMB_OWN_FRAC = 0.5       # a segment's vertices: weight above this fraction of its largest; chosen by hand
LIMB_MIN_VERTS = 20       # a segment with fewer vertices is not turned; chosen by hand

# ------------------------------------------------------------------------------------------ surface.py
WORK_SIDE = 640           # long side of the working raster (px); chosen by hand
ROUNDS = 4                # rim-target and solve rounds; chosen by hand
RIM_COS = 0.45            # |n · view| below this: a rim candidate; chosen by hand
RIM_NEAR_PX = 2           # a rim vertex lies within this many px (Euclidean disk) of the render's outline (faeaaee)
RIM_AHEAD_PX = (1.5, 2.5)  # the render must be background this far (px) out along the rim's 2D normal; by hand
FRAME_MARGIN_PX = 1.0     # rims closer than this (px) to the photo's edge are cut off by the frame (ae29617); by hand
MAX_OFFSET_FRAC = 0.25    # largest outward march, fraction of the person's height in pixels; chosen by hand
MIN_OFFSET_PX = 4         # the march reaches at least this many px; chosen by hand
SMOOTH = 1.0              # Laplacian weight against the rim constraints' 1.0; chosen by hand
ANCHOR = 1e-3             # weak pull of unconstrained vertices to zero displacement; chosen by hand
RIGID_STIFFNESS = 25.0    # edge weight inside ``rigid`` regions (fingers, toes, eyes) against 1.0; by hand (dd9c1df)
RIGID_CONSTRAINED = True  # rigid regions still follow the silhouette (stiffly); chosen by hand (dd9c1df)
UNFOLD_ITERATIONS = 10    # relaxation passes over folded faces; chosen by hand (dd9c1df)
DEPTH_RATIO = 0.6         # depth growth of front/back per unit of lateral growth of the rim; chosen by hand

# ------------------------------------------------------------------------------------------ garment.py
# (found, built and skinned with the garment tests' renders: skirt walking, long dress, long coat; ae29617, 23f3031)
MIN_BRIDGED = 0.12        # bridged rows needed, fraction of the hip-to-ankle height in the photo
BRIDGE_FILL = 0.85        # a row is bridged when this much of the gap between the legs is person…
OPEN_FILL = 0.5           # …and open (the legs seen apart) when less than this is
HEM_PROBE = 0.04          # rows (fraction of hip-to-ankle height) compared above and below a hem
HEM_PROBE_MIN_ROWS = 2    # … at least this many rows; chosen by hand
UNSEEN_MAX = 0.08         # a garment's bridge may pass this long (fraction of hip-to-ankle) where the legs touch
BRIDGE_START_MAX = 0.55   # a bridge that only begins below the knees is calves or feet held together, not a garment
                          # (a false mini-skirt over jeans, 334603c)
FLARE_FRAC = 0.03         # where the legs overlap in the view: an outline reaching this far beyond both legs…
FLARE_TOL = 0.005         # …(and nowhere more than this inside them; fractions of the height) is a garment
HEM_STEP = 0.8            # a tight garment's hem over legs that touch below it: the outline drops to this fraction
                          # of its width or less (pshuman_3930 ~0.64, the tight-dress render ~0.4) …
HEM_STEP_SPAN = 0.0125    # … within twice this (fraction of hip-to-ankle): crossed calves in trousers taper to 0.71
                          # over twice 0.025 but ~0.87 over twice this (render_skirt_cases); by hand (issue 27)
HEM_SIDE_SHARE = 0.2      # … and each side of the outline steps in by at least this share of the drop (a hem rings
                          # the garment; pshuman_pexels-zdmit's raised knee ends on one side only: a false skirt)
STEP_MAX = 0.9            # … found no lower than this (fraction of hip-to-ankle below the hips): the feet step too;
                          # above it a garment that fills the legs' gap is not cut by HEM_NARROWING (issue 27)
MIN_GAP_PX = 3            # narrower gaps say nothing (legs together)
HEM_NARROWING = 0.92      # below the knees, an outline this much narrower than above it is past the hem
MIN_LEG_FRAC = 0.15       # legs shorter than this fraction of the person's height in the photo: no garment search
GAP_START_FRAC = 0.08     # the gap is looked for from this far (fraction of hip-to-ankle) below the hips
KNEE_FRAC = 0.5           # the knees' row, fraction of hip-to-ankle below the hips (for the hem's narrowing)
WAIST_ABOVE_FRAC = 0.1    # the garment's top ring this far (fraction of hip-to-ankle) above the hips
MIN_GARMENT_ROWS = 4      # fewer valid rows make no garment
GARMENT_DEPTH_RATIO = 0.6  # depth growth per unit of lateral growth beyond the legs
DEPTH_MARGIN = 0.01       # metres of ease in front of and behind the legs
ENVELOPE_M = 0.03         # metres of photo rows over which the legs' per-row extremes are taken
                          # (the rings' depth ripple 3.01 → 1.11 cm in the garment test, 599fb21)
SMOOTH_K = 3              # half-width (rows) of the running mean over the outline's ends
PROFILE_SMOOTH_DIV = 20   # the legs' depth and width are smoothed over 1/this of the garment's rows …
PROFILE_SMOOTH_MIN = 2    # … and at least this many
ROWS = 12                 # at least this many rings…
ROW_SPACING_M = 0.02      # …and at most this far apart (along the profile's arc, 334603c: no 17 cm edges)
SEGMENTS = 72             # vertices per ring; chosen by hand
WAIST_RING_T = 0.08       # the rings ease out of the tuck (``WAIST_TUCK``) over this fraction of the garment's length
WAIST_TUCK = 0.9          # the top ring's size relative to the hips there (tucked inside the body surface)
PELVIS_FADE = 0.5         # fraction of the garment's length over which the weight moves from the pelvis to the thighs
SIDE_BLEND = 2.5          # half-width (in hip half-widths) of the blend between the two thighs across the middle
REST_RADIUS = (0.2, 0.28)  # metres: in the rest pose a garment's flare eases off from the first to at most the second

# ------------------------------------------------------------------------------------------ path.py
WARN_REPROJ_PCT = 3.0     # a mean 2D landmark error above this (% of height) warns the user; chosen by hand
WARN_IOU = 0.85           # a silhouette IoU below this warns the user; chosen by hand
WARN_VISIBLE = 20         # fewer clearly visible landmarks (of 33) warn the user; chosen by hand
IOU_SIDE = 1024           # long side (px) of the raster of the final silhouette IoU; chosen by hand
UNTEXTURED_GREY = 0.5     # vertex colour (sRGB) of a character built without the texture step; chosen by hand
