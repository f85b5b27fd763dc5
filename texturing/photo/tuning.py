"""The tuned numbers of photo texturing (``texturing/photo/``), one place, grouped by the module that uses them.

Each note says what the value controls and, in brackets, where it was set: ``[hand, ID]``: chosen by hand, no
measurement recorded, in since commit ID (``git show ID``); ``[ID: …]``: set or changed at ID against what is named.
The checks that exercise them: the known-truth texture renders (tests/pure/test_builtin_texture.py), the fill's rules
on synthetic parts (tests/pure/test_texture_fill_rules.py, "fill rules") and the light damping on known diffuse
colours (tests/pure/test_texture_light.py, "light tests"). Fixed facts (sRGB and luma constants, pixel centres, part
tables) are not here.
"""

# ----------------------------------------------------------------------------- visibility.py: what the photo shows
MAX_RASTER = 2048       # long side of the visibility z-buffer raster [hand, fd14fa8]
BAND_RASTER = 512       # long side of the raster the occlusion bands are computed on (many px wide) [hand, a00b6c5]
MASK_RASTER = 2048      # long side of the raster the person mask's maps are computed on [77963db: 25-Mpx photos]
DEPTH_TOL = 0.01        # metres behind the z-buffer's front surface still seen [hand, 0.012 → 0.01 a00b6c5]
SLOPE_CAP = 0.02        # metres: most the z-buffer's slope over a pixel adds to the tolerance [hand, a00b6c5]
ERODE_FRAC = 0.006      # mask erosion, fraction of the person's height… [hand, 0.004 → 0.006 dd9c1df]
ERODE_MIN_PX = 2        # …at least this many pixels [hand, fd14fa8]
COS_SEEN = 0.12         # n·view below this: not seen [hand, fd14fa8]
COS_FULL = 0.35         # n·view above this: full confidence in the photo colour [hand, fd14fa8]
BG_BAND_FRAC = 0.03     # within this fraction of the person's height from the mask's outline… [hand, 5783902]
BG_TOL = 0.08           # …a sample this close to the nearest background colour is background [hand, 5783902]
BAND_FRAC = 0.015       # occlusion band around a non-adjacent part in front, fraction of the height [hand, a00b6c5]
BEHIND = 0.05           # metres: a non-adjacent part up to this far behind still makes a band [hand, a00b6c5]
OCCLUDER_FRAC = 0.05    # beyond the band, pixels of the occluder's colour this close (× height)… [hand, a00b6c5]
OCCLUDER_TOL = 0.15     # …within this sRGB distance of the occluder's median colour are it… [hand, a00b6c5]
SHARED_FRAC = 0.2       # …unless this share of the part behind has it [7bca601: a face beside a hand, fill rules]
PART_COLOUR_MIN_PX = 30  # a part's median photo colour needs at least this many of its pixels [hand, a00b6c5]

# ------------------------------------------------------------------------------- light.py: highlights and shadows
REF_SIDE = 384          # the light reference works on the person's box at most this many px long [hand, a00b6c5]
REF_COARSE = 4          # its median on a copy this much coarser still… [0f571c9: speed, tools/bench_texture.py]
REF_COARSE_MIN_WINDOW = 5  # …no coarser than keeps the median's window this many coarse px wide [hand, 0f571c9]
REF_FRAC = 0.2          # side of the reference's square, × the person's height [da7e149: 0.05 → 0.2, light tests]
MAX_PATCH = 0.35        # a highlight or a shadow covers less than this share of its surroundings [da7e149, light tests]
MAX_STEEPNESS = 60.0    # a highlight's luminance changes < this × its peak per height (a print: more) [da7e149]
STEEP_WINDOW_DIV = 3    # the steepness is taken over 1/this of the reference's square [hand, da7e149]
HI, HI_KEEP = 1.5, 0.25  # above HI × the reference a highlight, HI_KEEP of its excess kept [da7e149: was 1.8/0.35]
LO, LO_FULL, SHADOW_EXP = 0.5, 0.35, 0.4  # below LO a shadow, r → r^SHADOW_EXP from LO_FULL down [da7e149]
MAX_GAIN = 2.2          # a shadow is brightened by at most this factor [da7e149: 1.8 → 2.2, light tests]
SHADOW_HUE_TOL = 0.35   # a shadow keeps its surroundings' hue: log channel ratios within this [hand, b733a53]
SHADOW_LOG_FLOOR = 0.004  # linear offset added before the logs of that hue test (dark colours) [hand, b733a53]

# ------------------------------------------------------------------------------------ face.py: the face in its place
MIN_VISIBILITY = 0.5    # a facial landmark is used at this weight (BlazePose visibility) or more [hand, a00b6c5]
MIN_POINTS = 5          # the face map needs at least this many usable features the camera sees [hand, a00b6c5]
MAX_SHIFT = {"face mesh": 0.8, "BlazePose": 0.35}  # largest correction, × the face's size [hand; mesh 0.8 1d47452]
MAX_SHIFT_OTHER = 0.35  # …for landmarks of any other source, as BlazePose's [hand, 1d47452]
ROT_PRIOR_PX = 20.0     # the head motion's priors: pixels of residual a radian of turn costs… [hand, b733a53]
SCALE_PRIOR_PX = 40.0   # …and a unit of log scale [hand, b733a53]
HEAD_MOTION_X_SCALE = (0.05, 0.05, 0.05, 0.01, 0.01, 0.05)  # fit's x_scale: turn, shift, log scale [hand, b733a53]
INNER, OUTER = 0.6, 1.0  # full correction within INNER × face size of its centre, none past OUTER × [hand, a00b6c5]

# ------------------------------------------------------------------------------------------ parts.py: part axes
HEAD_AXIS_M = 0.2       # metres: the head's axis along its up direction (heights use its direction) [hand, e182bcc]

# ----------------------------------------------------------------------- texture.py: sampler and the head's outline
NORMAL_AGREE = 0.3      # the standalone sampler's fill: vertices whose normals agree this much… [hand, a00b6c5]
SAMPLER_NEIGHBOURS = 6  # …among this many nearest [hand, a00b6c5]
FACE_DEPTH_TOL = 0.02   # metres: a facial feature point is seen at most this behind the z-buffer [hand, a00b6c5]
HEAD_MIN_PX = 20        # the top of the head is read where the head owns this many z-buffer pixels… [hand, e182bcc]
HEAD_COLUMNS = (20, 80)  # …in the columns between these percentiles of the head's own… [hand, e182bcc]
HAIR_REACH = 0.3        # …from this fraction of the fitted head's height above it… [hand, e182bcc]
HAIR_DOWN = 0.5         # …down to this fraction of it below its top… [hand, e182bcc]
MIN_HAIR_COLUMNS = 3    # …in at least this many columns that reach the mask… [hand, e182bcc]
MIN_HAIR_SAMPLES = 5    # …from at least this many person pixels [hand, 1d47452]
HAIR_ROWS = 3           # the outline's colour in the photo: at least this many pixels inside it… [hand, e182bcc]
INSIDE_FROM, INSIDE_TO = 0.0025, 0.006  # …from this to this × the height inside (past the soft edge) [1d47452]…
INSIDE_MIN_PX = 2       # …and from at least this many pixels in [hand, 1d47452]
BG_LIKE, BG_OUT = 0.08, 3  # …where not this close to the colour BG_OUT pixels outside the mask [1d47452]
BG_SEARCH_PX = 64       # that outside pixel is searched within this many pixels of the read ones [hand, 1d47452]
OUTLINE_REACH = 0.4     # the head's outline at a height: at most this × the head's width beyond it [hand, 186923c]

# -------------------------------------------------------------------------------------- fill.py: the unseen colours
BIN_M = 0.02            # metres along a part's axis per band of statistics [hand, a00b6c5]
RIM_PERCENTILE = 90.0   # a part's seen azimuths: this percentile is its rim… [hand, a00b6c5]
RIM_FROM = 0.5          # …and a seen sample's side weight rises from this fraction of it to 1 at it [hand, a00b6c5]
MIN_RIM_WEIGHT = 1.5    # a band with less side weight takes its neighbours' statistics [9cf55db: was 0.5]
MIN_BAND_SAMPLES = 3    # such a band chooses among them by its own seen colours when it has this many [hand, 66cd3a0]
LIGHT_RATIO = 1.8       # same_garment: brighter or darker by less than this factor… [hand, a00b6c5]
HUE_TOL = 0.2           # …and channels' log ratios differ from the garment's by less than this [hand, a00b6c5]
GARMENT_LOG_FLOOR = 0.02  # sRGB offset added before same_garment's logs (near-black channels) [hand, a00b6c5]
FRONT_FLOOR = 0.1       # a garment's front colour: seen colours weighted by cos azimuth plus this… [hand, a00b6c5]
MIN_FRONT_WEIGHT = 1.0  # …from the run's own bands if they weigh this much, else with joined parts' [hand, e182bcc]
SMOOTH_BANDS = 5        # running median over this many bands along the axis (a hem's step stays) [hand, a00b6c5]
DECAY_M = 0.04          # metres over which the seen residual fades into the unseen area [hand, a00b6c5]
SEEN_CONF = 0.5         # vertices at least this confident count as seen [hand, a00b6c5]
FACE_AZ = 30.0          # the face's skin: the head's seen colours within this azimuth of the camera… [hand, 66cd3a0]
MIN_FACE_SAMPLES = 10   # …when there are this many [hand, 66cd3a0]
MIN_CHEST_SAMPLES = 10  # the chest's front colour (the bare-arms rule) needs this many samples [hand, 7bca601]
HAIR_FROM = 0.6         # hair may hang over the torso above this fraction of the shoulders' height [hand, 9cf55db]
HIPS_BELOW = 0.4        # the hips (which may take the thighs' garment) lie below this fraction of it [23e1295]
INSERT_MAX_M = 0.15     # a run this long at most between one garment's runs is a front feature [39dcc9a: a chest print]
BARE_HUE_TOL = 0.1      # side samples this near the face's hue are bare arms [8154814: arms 0.01-0.03, camel coat 0.14]
FALLBACK_GREY = 0.5     # sRGB grey of every part when the photo shows none of the character [hand, a00b6c5]

# ------------------------------------------------------------------------ labels.py: garments as regions (issue 28)
KMEANS_K = 8            # colour models: k-means clusters before merging [hand, issue 28]
LIGHT_WEIGHT = 0.5      # CIELAB lightness weighted by this against a*, b* (shading moves L*) [hand, issue 28]
MERGE_DE = 12.0         # clusters nearer than this (weighted ΔE) are one garment [hand, issue 28: label renders]
MIN_SHARE = 0.005       # a cluster with less of the seen surface joins its nearest [hand, issue 28]
AXIAL_STRETCH = 4.0     # the walker's lengths along a part's axis count this many times [hand, issue 28: label renders]
EDGE_DE = 10.0          # the walker's edge between two seen vertices fades over this colour difference [hand]
DATA_WEIGHT = 1.0       # the colour posterior's pull at a seen vertex, × a typical edge weight [hand, issue 28]
PRIOR_WEIGHT = 0.05     # the garment layout's pull everywhere, × a typical edge weight [hand, issue 28: label renders]

# ---------------------------------------------------------------------------------- matcap.py: the photo's light
MATCAP_BINS = 8         # the photo's light, in bins of the normal's camera-frame (x, y)… [hand, e182bcc]
MIN_SHADE_SAMPLES = 5   # …with at least this many samples… [hand, e182bcc]
SHADE_MIN, SHADE_MAX = 0.3, 1.5  # …its factor between these [hand, e182bcc]
SHADE_PRIOR = 30        # a bin's factor is pulled towards 1 as if this many samples said 1… [23e1295: thin evidence]
SHADE_DEADBAND = 0.05   # …and factors move this much towards 1 (within it: 1) [23e1295: a flat light stays flat]
MATCAP_SMOOTH = 3       # bins of the box filter that smooths the filled matcap [hand, e182bcc]
