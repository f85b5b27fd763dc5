"""The person stage: find the person in a photo of any size and aspect, run BlazePose on a crop around
them, and map the 33 landmarks and the segmentation back to photo pixels.

How the person is found (there is no separate detector: tf2onnx cannot convert mediapipe's
pose_detection model, see tools/build_blazepose.py):

1. The photo is box-downscaled by an integer factor to at most ``WORK_SIDE`` pixels on its long side
   (a strided view averaged in place: an 8000×6000 photo never gets a second full-size copy).
2. Search: BlazePose runs on the whole frame letterboxed into a square; when its pose flag says no
   person, on overlapping square windows of decreasing size (the model expects the person to fill most
   of its crop, so a small person needs a small window).
3. Each hit is refined like mediapipe's tracking: the region of interest (rotation-free square) comes
   from the previous estimate's auxiliary points 33/34 (hip centre and full-body scale point),
   ``side = 2.5 × |p34 − p33|``, and the model runs again on it (``REFINE_STEPS`` times).
4. Several people: after each person is found, their box in the working image is painted over with
   the image's mean colour and the same window is searched again; once someone is found, windows
   sized like them (1.2× and 0.85× their height, where the painted boxes leave room) look for others.
   People under a third of the largest one's height are not counted. The largest person is used and
   a warning says how many were seen.
   A hit counts only when it is confirmed in its own ROI and its landmarks span ≥ 35 % of that ROI
   (the pose flag alone fires on textures: a spoon's reflection, in one photo).
5. The chosen person's final pass samples the full-resolution photo (box prefilter + bilinear), so
   landmarks and mask are as sharp as the photo allows. Landmarks are in photo pixels with pixel j
   spanning [j, j+1). The mask is the model's segmentation (logit > 0) upsampled separably into the
   photo, row band by row band; a photo alpha or ``<name>_mask.png`` replaces it.
"""

import os

import numpy as np

from ...errors import InputError, NoPersonError
from . import blazepose as bp
from ...geometry.image import box_downscale
from ...rigging.body.words import estimated_sentence
from .crops import paste_logits, sample_square
from .framing import bbox, largest_component, mask_components, outside_parts, user_mask_problem
from .load import Photo, load_photo, mask_path_for
from .tuning import (BODY_PAD_X, BODY_PAD_Y, FINE_LEVEL_WINDOWS, LEVEL_RATIO, MAX_COVERED, MAX_PASSES, MAX_PEOPLE,
                     MIN_FILL, MIN_OTHER_HEIGHT, MIN_PERSON_PX, MIN_WINDOW_FRACTION, OTHER_PERSON_SCALES,
                     POSE_THRESHOLD, REFINE_STEPS, ROI_MIN_EXTENT, ROI_MIN_SIDE, ROI_SCALE, SECOND_OPINION_SCALE,
                     SQUARE_TOL, TIGHT_FILL, TIGHTEN_EDGE_PX, TIGHTEN_SCALE, TIGHTEN_STEPS, USER_MASK_SCALE,
                     WINDOW_PER_PERSON, WINDOW_STEPS_PER_SIDE, WORK_SIDE)


class PersonResult:
    """What the person stage found (photo pixel coordinates, metres for the world landmarks)."""

    def __init__(self, **kw):
        self.landmarks2d = kw["landmarks2d"]  # (33, 2) x, y photo pixels
        self.landmarks_z = kw["landmarks_z"]  # (33,) relative depth, photo-pixel scale
        self.visibility = kw["visibility"]  # (33,) probability
        self.presence = kw["presence"]  # (33,) probability
        self.world = kw["world"]  # (33, 3) metres, origin between the hips, y down
        self.mask = kw["mask"]  # (H, W) bool
        self.mask_source = kw["mask_source"]  # "alpha", "file" or "blazepose"
        self.bbox = kw["bbox"]  # (x0, y0, x1, y1) of the mask, photo pixels, x1/y1 exclusive
        self.height_px = kw["height_px"]
        self.roi = kw["roi"]  # (cx, cy, side) of the final crop, photo pixels
        self.pose_score = kw["pose_score"]
        self.n_people = kw["n_people"]
        self.warnings = kw["warnings"]
        self.image_size = kw["image_size"]  # (width, height)
        self.estimated = list(kw.get("estimated", []))  # body parts outside the photo: "the legs below the knees"

    def coco17(self):
        """The 17 COCO keypoints (nose, eyes, ears, shoulders, elbows, wrists, hips, knees, ankles)."""
        return self.landmarks2d[list(bp.COCO17_FROM_BLAZEPOSE)]


# ------------------------------------------------------------------------------------------------ search


class _Estimate:
    """One model pass mapped into the frame of the image it was sampled from."""

    def __init__(self, out, cx, cy, side):
        s = side / bp.INPUT_SIZE
        x0, y0 = cx - side / 2.0, cy - side / 2.0
        self.out = out
        self.roi = (cx, cy, side)
        self.xy = out.landmarks[:, :2] * s + (x0, y0)
        self.z = out.landmarks[:, 2] * s
        self.aux = out.aux[:, :2] * s + (x0, y0)
        self.score = out.pose_flag

    def scaled(self, k):
        """The same estimate in an image ``k`` times the size of the one it was sampled from."""
        other = object.__new__(_Estimate)
        other.out, other.score = self.out, self.score
        other.roi = tuple(v * k for v in self.roi)
        other.xy, other.z, other.aux = self.xy * k, self.z * k, self.aux * k
        return other

    def next_roi(self):
        """Rotation-free square from the hip centre and the full-body scale point (mediapipe's ROI)."""
        c, p = self.aux[0], self.aux[1]
        side = ROI_SCALE * float(np.hypot(*(p - c)))
        # guard against a degenerate scale point: never smaller than the landmarks' extent
        ext = self.xy.max(0) - self.xy.min(0)
        side = max(side, ROI_MIN_EXTENT * float(ext.max()), ROI_MIN_SIDE)
        return float(c[0]), float(c[1]), side

    def seg_box(self):
        """Box (x0, y0, x1, y1, image pixels) of the largest region of the crop's segmentation, or None."""
        m, _ = largest_component(self.out.seg_logits > 0)
        box = bbox(m)
        if box is None:
            return None
        cx, cy, side = self.roi
        s = side / bp.INPUT_SIZE
        return np.array([cx - side / 2 + box[0] * s, cy - side / 2 + box[1] * s,
                         cx - side / 2 + box[2] * s, cy - side / 2 + box[3] * s])

    def fill(self):
        """How much of the ROI's side the person spans: their segmentation's extent (the landmarks' when there is
        none; a small person's landmarks can scatter while the segmentation still outlines them)."""
        b = self.seg_box()
        ext = (b[2:] - b[:2]) if b is not None else (self.xy.max(0) - self.xy.min(0))
        return float(ext.max()) / self.roi[2]

    def plausible(self):
        """A person fills a good part of their own ROI (a full body spans ~0.75 of it); a confident
        flag whose landmarks huddle in a corner of the crop is texture, not a person."""
        ext = self.xy.max(0) - self.xy.min(0)
        return self.score >= POSE_THRESHOLD and float(ext.max()) >= MIN_FILL * self.roi[2]

    def body_box(self):
        """Rough box around the body from the landmarks, with room for the top of the head and feet."""
        lo, hi = self.xy.min(0), self.xy.max(0)
        h = hi[1] - lo[1]
        pad = np.array([BODY_PAD_X * h, BODY_PAD_Y * h])
        return np.concatenate([lo - pad, hi + pad])


def _run(model, img, roi):
    cx, cy, side = roi
    return _Estimate(model(sample_square(img, cx, cy, side)), cx, cy, side)


def _runner(model, img, fine=None, f=1):
    """run(roi) in ``img``'s pixels. Squares smaller than the model's input are sampled from ``fine`` (the same
    picture ``f`` times larger, e.g. the full-resolution photo), so a small person is not upsampled from a
    downscaled copy; their estimate comes back in ``img``'s pixels."""

    def run(roi):
        cx, cy, side = roi
        if fine is not None and f > 1 and side < bp.INPUT_SIZE:
            return _run(model, fine, (cx * f, cy * f, side * f)).scaled(1.0 / f)
        return _run(model, img, roi)

    run.size = (img.shape[1], img.shape[0])  # the frame _tighten must not shrink a cut-off person into
    return run


def _refine(run, est, steps=REFINE_STEPS):
    """Re-run on the ROI the estimate implies. None unless the person is confirmed there (a hit in a
    search window that vanishes in its own ROI is a false alarm: textures, objects)."""
    for i in range(steps):
        nxt = run(est.next_roi())
        if nxt.score < POSE_THRESHOLD and i == 0:
            b = est.body_box()  # second opinion: a square around the landmarks
            side = SECOND_OPINION_SCALE * float(max(b[2] - b[0], b[3] - b[1]))
            nxt = run(((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0, side))
        if not nxt.plausible():
            return _tighten(run, est) if i > 0 else None
        est = nxt
    return _tighten(run, est)


def _tighten(run, est, steps=TIGHTEN_STEPS):
    """A crop the person fills loosely (the scale point of a small or odd-posed person can be off) gives poor
    landmarks: BlazePose's error jumps from ~1.5 % to ~15 % of the height between 60 % and 50 % fill (measured on
    the fixture renders at 130–150 px). Re-run on a square around the person's segmentation until the fill is right."""
    for _ in range(steps):
        if est.fill() >= TIGHT_FILL:
            break
        b = est.seg_box()
        w, h = run.size
        m = TIGHTEN_EDGE_PX * est.roi[2] / bp.INPUT_SIZE  # two pixels of the segmentation map
        if b is None or b[0] <= m or b[1] <= m or b[2] >= w - m or b[3] >= h - m:
            break  # a person cut off by the frame: their crop rightly reaches beyond it
        side = TIGHTEN_SCALE * float(max(b[2] - b[0], b[3] - b[1]))
        nxt = run(((b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0, side))
        if not nxt.plausible():
            break
        est = nxt
    return est


def _grid(h, w, side):
    """Square windows of ``side`` covering an h×w image with half-window steps."""
    step = side / WINDOW_STEPS_PER_SIDE
    nx = max(1, int(np.ceil((w - side) / step)) + 1)
    ny = max(1, int(np.ceil((h - side) / step)) + 1)
    xs = np.linspace(side / 2.0, w - side / 2.0, nx) if nx > 1 else [w / 2.0]
    ys = np.linspace(side / 2.0, h - side / 2.0, ny) if ny > 1 else [h / 2.0]
    return [(float(x), float(y), side) for y in ys for x in xs]


def _windows(h, w, min_side=0.0):
    """Search squares (cx, cy, side) in a h×w image, coarse to fine: the whole frame, then grids of squares
    shrinking by ``LEVEL_RATIO`` down to ``min_side``. BlazePose finds a person who fills 45–80 % of its crop
    (measured on the fixture renders); with half-window steps and this ratio every person between the frame's
    size and ``min_side`` / 1.5 lands in some window at such a fill."""
    yield [(w / 2.0, h / 2.0, float(max(h, w)))]
    short = float(min(h, w))
    side = short if abs(h - w) >= SQUARE_TOL * short else short * LEVEL_RATIO
    while side >= min_side:
        yield _grid(h, w, side)
        side *= LEVEL_RATIO


def _person_windows(h, w, ref_height, boxes):
    """Windows sized for another person like the ones found (1.2× and 0.85× their height), placed
    where the painted-over boxes leave room."""
    for scale in OTHER_PERSON_SCALES:
        side = min(scale * ref_height, float(max(h, w)))
        level = []
        for x, y, _ in _grid(h, w, side):
            win = (x - side / 2.0, y - side / 2.0, x + side / 2.0, y + side / 2.0)
            covered = sum(_overlap(win, b) for b in boxes) / (side * side)
            if covered <= MAX_COVERED:
                level.append((x, y, side))
        yield level


def _overlap(a, b):
    return max(0.0, min(a[2], b[2]) - max(a[0], b[0])) * max(0.0, min(a[3], b[3]) - max(a[1], b[1]))


def _find_people(model, work, progress=None, fine=None, f=1):
    """Every person found in the working image: list of refined estimates (work coordinates).

    Coarse-to-fine windows until someone is found (down to windows for the smallest person we promise to find,
    ``MIN_PERSON_PX`` in the photo, or ``MIN_WINDOW_FRACTION`` of the frame); then windows sized like that
    person look for others (people well under a third of the largest one's height are ignored). ``fine``/``f``:
    the photo at full resolution, for windows smaller than the model's input."""
    img = work.copy()
    fill = img.reshape(-1, img.shape[-1]).mean(0)
    h, w = img.shape[:2]
    run = _runner(model, img, fine, f)
    people = []
    boxes = []
    passes = [0]

    def search(level, min_height):
        for roi in level:
            if people and len(level) > FINE_LEVEL_WINDOWS:
                return  # a fine level (small people): the first one found is enough, the rest costs seconds
            while len(people) < MAX_PEOPLE and passes[0] < MAX_PASSES:
                est = run(roi)
                passes[0] += 1
                if est.score < POSE_THRESHOLD:
                    break
                est = _refine(run, est)
                passes[0] += REFINE_STEPS
                if est is None:
                    break
                if any(_inside(est.aux[0], b) for b in boxes):
                    break  # the same person again: this window holds nobody new
                box = est.body_box()
                if box[3] - box[1] < min_height:
                    break
                people.append(est)
                boxes.append(box)
                x0, y0, x1, y1 = _clip_box(box, w, h)
                img[y0:y1, x0:x1] = fill
                if progress:
                    progress(min(0.6, 0.1 + 0.1 * len(people)), "Finding the person")

    min_side = max(WINDOW_PER_PERSON * MIN_PERSON_PX / f, MIN_WINDOW_FRACTION * min(h, w))
    for level in _windows(h, w, min_side):
        search(level, 0.0)
        if people:
            break
    if people:
        ref = max(b[3] - b[1] for b in boxes)
        for level in _person_windows(h, w, ref, boxes):
            if len(level) <= FINE_LEVEL_WINDOWS:
                search(level, MIN_OTHER_HEIGHT * ref)
    return people


def _inside(pt, box):
    return box[0] <= pt[0] <= box[2] and box[1] <= pt[1] <= box[3]


def _clip_box(box, w, h):
    x0, y0 = max(int(np.floor(box[0])), 0), max(int(np.floor(box[1])), 0)
    x1, y1 = min(int(np.ceil(box[2])), w), min(int(np.ceil(box[3])), h)
    return x0, y0, x1, y1


# ----------------------------------------------------------------------------------------------- public


def detect_person(photo, progress=None, model=None, threads=None):
    """Find the person in ``photo`` (a Photo or a path) and return a PersonResult.

    Raises NoPersonError when nobody is found, InputError when the person is under 128 px tall or
    the file cannot be read."""
    if not isinstance(photo, Photo):
        photo = load_photo(os.fspath(photo))
    name = os.path.basename(photo.path) if photo.path else "the photo"
    model = model or bp.default_model(threads)
    rgb = photo.rgb
    H, W = rgb.shape[:2]
    warnings = []
    if progress:
        progress(0.0, "Finding the person")

    f = max(1, int(np.ceil(max(H, W) / WORK_SIDE)))
    work = box_downscale(rgb, f)
    n_people = 0
    user_mask = photo.mask if photo.mask is not None and photo.mask.any() else None

    people = _find_people(model, work, progress, fine=rgb, f=f)
    if user_mask is not None:
        n_people = mask_components(user_mask)
        if not people:
            # the user's mask says where the person is: search a square around it
            bx = bbox(largest_component(user_mask[::f, ::f])[0])
            if bx is not None:
                cx, cy = (bx[0] + bx[2]) / 2.0, (bx[1] + bx[3]) / 2.0
                side = USER_MASK_SCALE * max(bx[2] - bx[0], bx[3] - bx[1])
                run = _runner(model, work, rgb, f)
                est = run((cx, cy, side))
                if est.score >= POSE_THRESHOLD:
                    est = _refine(run, est)
                    people = [est] if est is not None else []
    if not people:
        raise NoPersonError(
            f"No person found in {name}: use a photo that shows one person's whole body, at least "
            f"{MIN_PERSON_PX} px tall and filling a good part of the frame (crop the photo if the person is small)."
        )
    n_people = max(n_people, len(people))
    if progress:
        progress(0.7, "Finding the person")

    def height_of(est):
        b = est.body_box()
        return b[3] - b[1]

    best = max(people, key=height_of)
    if n_people > 1:
        warnings.append(f"{n_people} people were found in {name}; the largest one is used.")

    if f == 1:
        est = best  # the working image is the photo: the refined estimate is final
    else:  # final pass on the full-resolution photo
        cx, cy, side = best.next_roi()
        est = _run(model, rgb, (cx * f, cy * f, side * f))
        if est.score < POSE_THRESHOLD:  # keep the working-image estimate
            est = best.scaled(f)
        else:
            est = _tighten(_runner(model, rgb), est)
    if user_mask is not None:
        why = user_mask_problem(user_mask, est.xy, est.out.visibility, (W, H))
        if why:
            what = ("The photo's transparency" if photo.mask_source == "alpha"
                    else f"The mask file {os.path.basename(mask_path_for(photo.path))}")
            warnings.append(f"{what} was not used as the person mask: {why}.")
            user_mask = None
            n_people = len(people)
    if progress:
        progress(0.85, "Person mask")

    if user_mask is not None:
        mask = user_mask
        mask_source = photo.mask_source
    else:
        mask = paste_logits(est.out.seg_logits, *est.roi, (H, W))
        mask, _ = largest_component(mask)
        mask_source = "blazepose"
    box = bbox(mask)
    if box is None:
        raise NoPersonError(f"No person found in {name}: the person mask is empty.")
    height = box[3] - box[1]
    if height < MIN_PERSON_PX:
        raise InputError(
            f"The person in {name} is only {height} px tall: the photo is too small. "
            f"Use a photo where the person is at least {MIN_PERSON_PX} px tall."
        )
    estimated = outside_parts(est.xy, (W, H), height)
    if estimated:
        warnings.append(estimated_sentence(estimated))
    if progress:
        progress(1.0, "Person found")
    return PersonResult(
        landmarks2d=est.xy.astype(np.float32),
        landmarks_z=est.z.astype(np.float32),
        visibility=est.out.visibility.astype(np.float32),
        presence=est.out.presence.astype(np.float32),
        world=est.out.world.astype(np.float32),
        mask=mask,
        mask_source=mask_source,
        bbox=box,
        height_px=int(height),
        roi=tuple(float(v) for v in est.roi),
        pose_score=float(est.score),
        n_people=int(n_people),
        warnings=warnings,
        image_size=(W, H),
        estimated=estimated,
    )
