"""The person stage (inference/photo/person.py): accuracy on rendered photos against their ground truth, and
each kind of bad input."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from PIL import Image

from character_from_photo.errors import InputError, NoPersonError
from character_from_photo.inference.photo import blazepose as bp
from character_from_photo.inference.photo import person

from photo_fixture import rendered_photos  # noqa: F401  (session fixture: tests/fixtures/photo_fixture.py)

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MIN_MASK_IOU = 0.93
MAX_LANDMARK_ERR = 0.02  # of the person's height


def _save(arr, path):
    Image.fromarray(np.asarray(arr)).save(path)
    return str(path)


def _astronaut():
    from skimage import data

    return data.astronaut()  # bundled with scikit-image: a real photo of a person (upper body)


def _name(item):
    return item.get("name") or os.path.basename(str(item["photo"]))


def _iou(a, b):
    return float((a & b).sum() / max((a | b).sum(), 1))


# ------------------------------------------------------------------------------------- bad inputs


def test_noise_has_no_person(tmp_path):
    rng = np.random.default_rng(0)
    path = _save((rng.random((480, 640, 3)) * 255).astype(np.uint8), tmp_path / "noise.png")
    with pytest.raises(NoPersonError, match=r"No person found in noise\.png"):
        person.detect_person(path)


def _landscape(h=600, w=900, seed=1):
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.zeros((h, w, 3), np.float32)
    img[...] = np.stack([0.45 + 0.3 * y / h, 0.6 + 0.2 * y / h, 0.95 - 0.1 * y / h], -1)  # sky
    for k, (amp, base, col) in enumerate([(40, 0.55, (0.35, 0.5, 0.3)), (60, 0.7, (0.2, 0.45, 0.15))]):
        ridge = h * base + amp * np.sin(x / (90 + 40 * k) + k) + 15 * np.sin(x / 23.0)
        img[y > ridge] = col
    tex = rng.standard_normal((h // 4, w // 4, 1)).astype(np.float32)
    img += 0.05 * np.kron(tex, np.ones((4, 4, 1), np.float32))
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def test_landscape_has_no_person(tmp_path):
    path = _save(_landscape(), tmp_path / "landscape.png")
    with pytest.raises(NoPersonError, match=r"No person found in landscape\.png"):
        person.detect_person(path)


def test_object_photo_has_no_person(tmp_path):
    from skimage import data

    path = _save(data.coffee(), tmp_path / "coffee.png")  # a cup whose spoon fooled an early version
    with pytest.raises(NoPersonError, match="No person found"):
        person.detect_person(path)


def test_truncated_file_names_the_file(tmp_path):
    good = _save(_astronaut(), tmp_path / "full.png")
    data = open(good, "rb").read()
    bad = tmp_path / "cut_off.png"
    bad.write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError, match=r"cut_off\.png"):
        person.detect_person(str(bad))


def test_non_image_names_the_file(tmp_path):
    bad = tmp_path / "notes.jpg"
    bad.write_text("this is not a photo\n" * 50)
    with pytest.raises(InputError, match=r"notes\.jpg"):
        person.detect_person(str(bad))


def test_real_photo_alpha_and_mask_file_are_used(tmp_path):
    img = _astronaut()
    h, w = img.shape[:2]
    gt = np.zeros((h, w), bool)
    gt[20:500, 30:380] = True  # any user mask: it must come back as given
    rgba = np.dstack([img, np.where(gt, 255, 0).astype(np.uint8)])
    res = person.detect_person(_save(rgba, tmp_path / "alpha.png"))
    assert res.mask_source == "alpha" and np.array_equal(res.mask, gt)
    _save(img, tmp_path / "plain.png")
    _save(np.where(gt, 255, 0).astype(np.uint8), tmp_path / "plain_mask.png")
    res2 = person.detect_person(str(tmp_path / "plain.png"))
    assert res2.mask_source == "file" and np.array_equal(res2.mask, gt)
    # without a mask the model's own segmentation is used; the astronaut is found
    res3 = person.detect_person(_save(img, tmp_path / "astronaut.png"))
    assert res3.mask_source == "blazepose" and res3.pose_score > 0.9
    nose = res3.landmarks2d[0]  # the face is near (200, 100) in this photo
    assert 150 < nose[0] < 260 and 50 < nose[1] < 160


_BIG_SCRIPT = textwrap.dedent(
    """
    import resource, sys, time
    sys.path.insert(0, {tests!r})
    import conftest  # installs the character_from_photo package alias
    from character_from_photo.inference.photo import person
    t = time.perf_counter()
    res = person.detect_person({path!r})
    dt = time.perf_counter() - t
    # VmHWM is this process image's own peak; ru_maxrss would include the parent's RSS at fork time
    hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM:")]
    rss = int(hwm[0].split()[1]) / 1024.0 if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print("RESULT", res.mask.shape[1], res.mask.shape[0], res.height_px, f"{{dt:.2f}}", f"{{rss:.0f}}")
    """
)


@pytest.mark.slow
def test_8000x6000_photo_bounded_memory(tmp_path):
    big = Image.fromarray(_astronaut()).resize((5400, 5400), Image.BILINEAR)
    canvas = Image.new("RGB", (8000, 6000), (90, 110, 130))
    canvas.paste(big, (1300, 300))
    path = str(tmp_path / "huge.jpg")
    canvas.save(path, quality=90)
    del big, canvas
    script = _BIG_SCRIPT.format(tests=os.path.join(ROOT, "tests", "pure"), path=path)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("RESULT"))
    _, w, h, height, dt, rss = line.split()
    print(f"8000x6000 photo: {dt} s, peak RSS {rss} MiB, person {height} px tall")
    # a 48 MP JPEG is decoded at half size by the JPEG decoder (inference/photo.MAX_DECODE_PIXELS)
    assert (int(w), int(h)) == (4000, 3000)
    assert int(height) > 1500
    # the float32 RGB photo alone is 137 MiB; the stage adds a bounded amount on top
    assert float(rss) < 900, f"peak RSS {rss} MiB"


# -------------------------------------------------------------------------------- rendered photos


@pytest.fixture(scope="module")
def detections(rendered_photos):  # noqa: F811
    return [(item, person.detect_person(str(item["photo"]))) for item in rendered_photos]


def test_mask_iou_on_rendered_photos(detections):
    for item, res in detections:
        iou = _iou(res.mask, np.asarray(item["mask"], bool))
        print(f"{_name(item)}: mask IoU {iou:.4f}")
        assert iou >= MIN_MASK_IOU, f"{item['photo']}: mask IoU {iou:.4f}"


def test_landmarks_on_rendered_photos(detections):
    for item, res in detections:
        gt = np.asarray(item["coco17"], np.float64)
        got = res.landmarks2d[list(bp.COCO17_FROM_BLAZEPOSE)]
        err = np.linalg.norm(got - gt, axis=1).mean() / float(item["height_px"])
        print(f"{_name(item)}: mean COCO-17 error {100 * err:.2f}% of height")
        assert err <= MAX_LANDMARK_ERR, f"{item['photo']}: mean landmark error {100 * err:.2f}% of height"
        assert res.n_people == 1 and not res.warnings
        assert res.world.shape == (33, 3)
        # metric world landmarks: shoulder-to-ankle span of an adult is 1.1–1.6 m
        span = np.linalg.norm(res.world[11:13].mean(0) - res.world[27:29].mean(0))
        assert 0.9 < span < 1.8


def test_several_people_largest_is_used(tmp_path, rendered_photos):  # noqa: F811
    item = rendered_photos[0]
    img = Image.open(str(item["photo"])).convert("RGB")
    w, h = img.size
    small = img.resize((int(w * 0.8), int(h * 0.8)), Image.BILINEAR)
    canvas = Image.new("RGB", (2 * w, h), tuple(int(v) for v in np.asarray(img)[2, 2]))
    canvas.paste(small, (0, h - small.size[1]))
    canvas.paste(img, (w, 0))
    res = person.detect_person(_save(canvas, tmp_path / "two_people.png"))
    assert res.n_people == 2
    assert any("2 people" in msg for msg in res.warnings)
    # the larger person (right half) was used
    gt = np.asarray(item["coco17"], np.float64) + (w, 0)
    err = np.linalg.norm(res.coco17() - gt, axis=1).mean() / float(item["height_px"])
    assert err <= MAX_LANDMARK_ERR


def test_person_under_128px_is_too_small(tmp_path, rendered_photos):  # noqa: F811
    item = rendered_photos[0]
    img = Image.open(str(item["photo"])).convert("RGB")
    s = 110.0 / float(item["height_px"])
    tiny = img.resize((max(64, int(img.size[0] * s)), max(64, int(img.size[1] * s))), Image.LANCZOS)
    with pytest.raises(InputError, match="too small"):
        person.detect_person(_save(tiny, tmp_path / "tiny.png"))
    # the same small person inside a larger frame: found by the search windows, still too small
    canvas = Image.new("RGB", (max(320, tiny.size[0] + 40), max(320, tiny.size[1] + 40)),
                       tuple(int(v) for v in np.asarray(tiny)[1, 1]))
    canvas.paste(tiny, (20, 20))
    with pytest.raises(InputError, match="too small"):
        person.detect_person(_save(canvas, tmp_path / "tiny_in_frame.png"))


# ------------------------------------------------------------------------ real-world variants of the renders

import photo_variants as pv  # noqa: E402


def _landmark_err(res, gt_coco17, height_px):
    return float(np.linalg.norm(res.coco17() - gt_coco17, axis=1).mean() / height_px)


def _item(rendered_photos, name="a_pose_average"):  # noqa: F811
    return next(i for i in rendered_photos if i["name"] == name)


@pytest.mark.parametrize("orientation", [3, 6, 8])
def test_sideways_photo_is_found_upright(tmp_path, rendered_photos, orientation):  # noqa: F811
    item = _item(rendered_photos)
    rgb = np.asarray(Image.open(item["photo"]).convert("RGB"))
    path = pv.save_with_orientation(rgb, str(tmp_path / "phone.jpg"), orientation, quality=92)
    res = person.detect_person(path)
    assert _landmark_err(res, item["coco17"], item["height_px"]) <= MAX_LANDMARK_ERR
    assert _iou(res.mask, np.asarray(item["mask"], bool)) >= MIN_MASK_IOU


def test_16_bit_greyscale_person_is_found(tmp_path, rendered_photos):  # noqa: F811
    item = _item(rendered_photos, "walking_slim_skirt")
    grey = np.asarray(Image.open(item["photo"]).convert("L")).astype(np.uint16) * 257
    Image.fromarray(grey).save(tmp_path / "g16.png")
    res = person.detect_person(str(tmp_path / "g16.png"))
    assert _landmark_err(res, item["coco17"], item["height_px"]) <= 1.5 * MAX_LANDMARK_ERR
    assert _iou(res.mask, np.asarray(item["mask"], bool)) >= MIN_MASK_IOU - 0.03


def test_nearly_opaque_alpha_gives_the_models_mask(tmp_path, rendered_photos):  # noqa: F811
    """Issue 14's black slab: alpha opaque but for a few pixels was taken as the mask (the whole frame)."""
    item = _item(rendered_photos)
    rgb = np.asarray(Image.open(item["photo"]).convert("RGB"))
    alpha = np.full(rgb.shape[:2], 255, np.uint8)
    alpha[:3, :50] = 0
    _save(np.dstack([rgb, alpha]), tmp_path / "nearly.png")
    res = person.detect_person(str(tmp_path / "nearly.png"))
    assert res.mask_source == "blazepose"
    assert _iou(res.mask, np.asarray(item["mask"], bool)) >= MIN_MASK_IOU


def test_mask_that_misses_the_person_is_ignored(tmp_path, rendered_photos):  # noqa: F811
    item = _item(rendered_photos)
    rgb = np.asarray(Image.open(item["photo"]).convert("RGB"))
    h, w = rgb.shape[:2]
    blob = np.zeros((h, w), np.uint8)
    blob[: h // 4, : w // 5] = 255  # a clean, binary mask of the wrong thing (top-left corner)
    _save(rgb, tmp_path / "p.png")
    _save(blob, tmp_path / "p_mask.png")
    res = person.detect_person(str(tmp_path / "p.png"))
    assert res.mask_source == "blazepose"
    assert any("p_mask.png was not used" in m and "does not cover the person" in m for m in res.warnings)
    assert _iou(res.mask, np.asarray(item["mask"], bool)) >= MIN_MASK_IOU
    # the right mask is used as given
    _save(np.where(item["mask"], 255, 0).astype(np.uint8), tmp_path / "p_mask.png")
    res = person.detect_person(str(tmp_path / "p.png"))
    assert res.mask_source == "file" and np.array_equal(res.mask, item["mask"]) and not res.warnings


def test_person_cut_at_the_thighs(tmp_path, rendered_photos):  # noqa: F811
    item = _item(rendered_photos)
    rgb = np.asarray(Image.open(item["photo"]).convert("RGB"))
    hip_y = item["coco17"][11:13, 1].mean()
    knee_y = item["coco17"][13:15, 1].mean()
    cut = int(round((hip_y + knee_y) / 2))  # mid-thigh
    _save(rgb[:cut], tmp_path / "thighs.png")
    res = person.detect_person(str(tmp_path / "thighs.png"))
    assert res.estimated == ["the legs from the knees down"], res.estimated
    assert any(m == "The legs from the knees down are outside the photo and were estimated." for m in res.warnings)
    # what is in the photo is still where it should be
    top = [0, 5, 6, 7, 8, 11, 12]
    err = np.linalg.norm(res.coco17()[top] - item["coco17"][top], axis=1).mean() / item["height_px"]
    assert err <= MAX_LANDMARK_ERR
    # the whole frame: nothing estimated
    full = person.detect_person(item["photo"])
    assert full.estimated == [] and not any("outside the photo" in m for m in full.warnings)


def test_feet_cut_off(tmp_path, rendered_photos):  # noqa: F811
    item = _item(rendered_photos, "walking_slim_skirt")
    rgb = np.asarray(Image.open(item["photo"]).convert("RGB"))
    ankle_y = item["coco17"][15:17, 1].min()  # the higher ankle
    knee_y = item["coco17"][13:15, 1].max()   # the lower knee
    cut = int(round(0.5 * (knee_y + ankle_y)))
    assert knee_y < cut < ankle_y  # both knees in the photo, both ankles out
    _save(rgb[:cut], tmp_path / "shins.png")
    res = person.detect_person(str(tmp_path / "shins.png"))
    assert res.estimated == ["the legs below the knees"], res.estimated


@pytest.mark.parametrize("height,frame,where", [(256, 1536, (0.78, 0.25)), (150, 1024, (0.2, 0.8)),
                                                (140, 600, (0.5, 0.5))])
def test_small_person_in_a_big_frame(tmp_path, rendered_photos, height, frame, where):  # noqa: F811
    item = _item(rendered_photos, "walking_slim_skirt")
    img = Image.open(item["photo"]).convert("RGB")
    s = height / float(item["height_px"])
    small = img.resize((round(img.width * s), round(img.height * s)), Image.LANCZOS)
    bg = tuple(int(v) for v in np.asarray(img)[3, 3])
    canvas = Image.new("RGB", (frame, frame), bg)
    x0 = int(where[0] * frame - small.width / 2)
    y0 = int(where[1] * frame - small.height / 2)
    canvas.paste(small, (x0, y0))
    res = person.detect_person(_save(canvas, tmp_path / "small.png"))
    gt = item["coco17"] * s + (x0, y0)
    assert _landmark_err(res, gt, height) <= 1.5 * MAX_LANDMARK_ERR
    assert abs(res.height_px - height) <= 0.12 * height
    assert res.n_people == 1
