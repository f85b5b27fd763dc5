"""The photo stage's tuned numbers, in one place: the limits and checks of photo reading, the face mesh's crops, the
crop resampling, the framing checks and the person search.

Plain module constants, grouped by the module that uses them; each module imports the ones it needs by name
(``from .tuning import MIN_PERSON_PX, ...``), so ``person.MIN_PERSON_PX``, ``load.MAX_DECODE_PIXELS`` etc. still
work. Each value's note says what it controls and where it was measured; "chosen by hand" says so where nothing
more is known. Commit ids name where a value came in. The person stage's numbers were set against the rendered
test people (tests/fixtures/render_people.py) and their real-world variants (tests/pure/test_person.py).

Not here (not tuned): facts of the models and formats (BlazePose's 256² input, the face mesh's 192² input, 33 and
468 points, landmark and feature indices, Pillow's modes, EXIF tags, JPEG's 1/8 DCT scaling, 8- and 16-bit
ranges and the 8-bit midpoint 128 that binarises alpha and mask files), pixel-centre offsets (0.5), halves of a
square's side about its centre, the sigmoid's overflow clip (±80), onnxruntime's log level, cache sizes, progress
fractions, and the row-band budget of ``crops.box_downscale`` (a downscaler that belongs to geometry/).
"""

# ------------------------------------------------------------------------------------------ load.py
MIN_SIDE = 64                  # smaller images cannot hold a 128 px person
MAX_PIXELS = 100_000_000       # above this Pillow's decompression-bomb guard is right to refuse
# JPEGs larger than this are decoded at half (or a quarter…) size by the decoder's own DCT scaling: nothing
# downstream uses more (the person stage works on ≤ 1024 px, the texture is at most 4096² for the whole body),
# and a 24-megapixel phone photo then reads in a fraction of the time and memory (tools/bench_photo.py, f2e0437)
MAX_DECODE_PIXELS = 16_000_000
UPRIGHT_DECODE_AREA = 4        # previews decode a JPEG at ≥ this × max_side² px (twice the side); by hand (f2e0437)
# a cut-out: at least this share of the frame transparent and this share opaque …
CUTOUT_MIN_TRANSPARENT = 0.10
CUTOUT_MIN_OPAQUE = 0.01
# … its largest opaque region holding this share of the opaque pixels (one person, not confetti) …
CUTOUT_MAIN_REGION = 0.7
# … and few pixels in between (soft edges are fine, a translucent wash is not)
MASK_MAX_GREY = 0.05           # share of the frame with values between GREY_LO and GREY_HI
GREY_LO = 0.1                  # a mask value above this (of 1) …
GREY_HI = 0.9                  # … and below this is grey; chosen by hand (c1bd54f, the photo-variant tests)
MASK_CHECK_SIDE = 512          # masks are judged on a copy this size (connected regions, grey share)

# ------------------------------------------------------------------------------------------ face_mesh.py
# (b733a53: chosen with the face-alignment renders, tests/pure/test_face_mesh_corners.py)
FACE_ROI_SCALE = 2.4           # crop side / max(eye-to-eye, EYES_MOUTH_FACTOR × eyes-to-mouth) from BlazePose
EYES_MOUTH_FACTOR = 1.3        # eyes-to-mouth distance counted this many times in the face's size
REFINE_SCALE = 1.5             # crop side / the face mesh points' box (mediapipe's face ROI rule)
FACE_REFINE_STEPS = 2          # crops taken again from the face mesh's own points
MIN_PRESENCE = 0.5             # face-landmark visibility and face-mesh presence needed to go on
MIN_FACE_PX = 24               # smaller faces (eyes to mouth in pixels, × 2) are not worth a crop

# ------------------------------------------------------------------------------------------ crops.py
MASK_BAND_ROWS = 512           # rows of the full-resolution mask computed at once (memory); chosen by hand
PASTE_GRID_FACTOR = 4          # a square over this × the logit map's side is pasted on a coarser grid (the edge moves
                               # by under k/2 px); chosen by hand

# ------------------------------------------------------------------------------------------ framing.py
FRAMING_MASK_SIDE = 512        # user masks are judged on a copy about this size (regions, cover); chosen by hand
MIN_COMPONENT_FRAC = 0.15      # a mask region counts as a person at this fraction of the largest's size; by hand
OUTSIDE_MARGIN = 0.01          # a landmark this far (fraction of the height) beyond the frame is outside (c1bd54f)
COVER_MIN = 0.6                # a user mask must hold this share of the person's clearly visible body landmarks
VISIBLE_MIN = 0.5              # a landmark with at least this visibility is clearly visible; chosen by hand
COVER_MIN_LANDMARKS = 4        # with fewer clearly seen landmarks the mask is not judged; chosen by hand
COVER_GROW = 0.02              # the mask is grown by this fraction of its side (a wrist at the outline); by hand

# ------------------------------------------------------------------------------------------ person.py
WORK_SIDE = 1024               # long side of the working copy used for the search
POSE_THRESHOLD = 0.5           # pose flag above which a crop holds a person
MIN_PERSON_PX = 128            # shorter people cannot give usable landmarks
ROI_SCALE = 2.5                # side of the ROI / distance hip centre → scale point (mediapipe: 2 × 1.25)
ROI_MIN_EXTENT = 1.1           # the ROI is at least this × the landmarks' extent (a degenerate scale point); by hand
ROI_MIN_SIDE = 8.0             # … and at least this many pixels; chosen by hand
REFINE_STEPS = 2               # re-runs of a hit on the ROI its estimate implies
SECOND_OPINION_SCALE = 1.15    # a hit lost in its ROI is tried once on a square this × its landmark box; by hand
BODY_PAD_X = 0.12              # the body box around the landmarks is grown sideways by this × their height …
BODY_PAD_Y = 0.15              # … and up and down by this (the top of the head, the feet); chosen by hand
MIN_FILL = 0.35                # landmarks of a confirmed person span at least this fraction of their ROI
                               # (the pose flag alone fires on textures: a spoon's reflection, in one photo)
TIGHT_FILL = 0.6               # below this the ROI is tightened around the landmarks: BlazePose's error jumps from
                               # ~1.5 % to ~15 % of the height between 60 % and 50 % fill (fixture renders at
                               # 130–150 px, f143d67)
TIGHTEN_STEPS = 2              # at most this many tightened re-runs (f143d67)
TIGHTEN_SCALE = 1.3            # a tightened square is this × the segmentation's box (f143d67)
TIGHTEN_EDGE_PX = 2.0          # segmentation-map pixels from the frame's edge that mean a cut-off person (f143d67)
MAX_PEOPLE = 6                 # people searched for at most
MAX_PASSES = 160               # bounds the search on photos without anyone in them
WINDOW_STEPS_PER_SIDE = 2.0    # search windows step by their side / this (half-window steps)
LEVEL_RATIO = 0.6              # side of one search level / the previous one: BlazePose finds a person who fills
                               # 45–80 % of its crop (fixture renders, c1bd54f)
SQUARE_TOL = 0.2               # a frame whose sides differ by less than this share is searched as a square first
WINDOW_PER_PERSON = 1.5        # the finest windows are this × the smallest person we promise to find (c1bd54f)
FINE_LEVEL_WINDOWS = 30        # a level with more windows than this looks for one person, not for everyone (600119d)
MIN_WINDOW_FRACTION = 1.0 / 7.0  # the finest search windows are at least this share of the frame's short side
OTHER_PERSON_SCALES = (1.2, 0.85)  # windows for more people, × the height of the one found; chosen by hand
MAX_COVERED = 0.4              # such a window is searched when the painted-over boxes cover at most this share
MIN_OTHER_HEIGHT = 0.33        # people under this × the largest one's height are not counted; chosen by hand
USER_MASK_SCALE = 1.2          # with no one found, a square this × the user mask's box is searched; chosen by hand
