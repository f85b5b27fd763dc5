"""Photo loading: masks from alpha or a sibling file, orientation, and messages that name the file."""

import numpy as np
import pytest
from PIL import Image

from character_from_photo.errors import InputError
from character_from_photo.inference.photo.load import load_photo


def _person_rgba(w=200, h=300):
    rgba = np.zeros((h, w, 4), np.uint8)
    rgba[..., :3] = (30, 120, 200)
    rgba[50:250, 60:140, 3] = 255
    return rgba


def test_alpha_becomes_the_mask(tmp_path):
    rgba = _person_rgba()
    Image.fromarray(rgba).save(tmp_path / "p.png")
    photo = load_photo(str(tmp_path / "p.png"))
    assert photo.mask_source == "alpha"
    np.testing.assert_array_equal(photo.mask, rgba[..., 3] > 0)
    assert photo.rgb.shape == (300, 200, 3) and photo.rgb.dtype == np.float32
    np.testing.assert_allclose(photo.rgb[0, 0], np.array([30, 120, 200]) / 255, atol=1e-6)


def test_opaque_alpha_is_not_a_mask(tmp_path):
    rgba = _person_rgba()
    rgba[..., 3] = 255
    Image.fromarray(rgba).save(tmp_path / "p.png")
    assert load_photo(str(tmp_path / "p.png")).mask is None


def test_sibling_mask_file_is_used(tmp_path):
    rgba = _person_rgba()
    Image.fromarray(rgba[..., :3]).save(tmp_path / "p.jpg", quality=95)
    Image.fromarray(rgba[..., 3]).save(tmp_path / "p_mask.png")
    photo = load_photo(str(tmp_path / "p.jpg"))
    assert photo.mask_source == "file"
    np.testing.assert_array_equal(photo.mask, rgba[..., 3] > 0)


def test_mask_of_another_size_is_ignored_with_a_warning(tmp_path):
    Image.fromarray(_person_rgba()[..., :3]).save(tmp_path / "p.png")
    Image.fromarray(np.zeros((10, 10), np.uint8)).save(tmp_path / "p_mask.png")
    photo = load_photo(str(tmp_path / "p.png"))
    assert photo.mask is None
    assert any("p_mask.png was ignored" in w and "10×10 px but the photo is 200×300 px" in w for w in photo.warnings)


def test_exif_orientation_is_applied(tmp_path):
    rgb = np.zeros((100, 200, 3), np.uint8)
    rgb[:, :100] = 255  # left half white
    img = Image.fromarray(rgb)
    exif = img.getexif()
    exif[0x0112] = 6  # rotate 90° clockwise to display
    img.save(tmp_path / "r.jpg", exif=exif, quality=95)
    photo = load_photo(str(tmp_path / "r.jpg"))
    assert photo.rgb.shape[:2] == (200, 100)
    assert photo.rgb[:100].mean() > 0.9 and photo.rgb[100:].mean() < 0.1  # white half now on top


@pytest.mark.parametrize("content,match", [
    (b"", "damaged|not an image"),
    (b"hello, this is text", "not an image"),
])
def test_non_images_are_named(tmp_path, content, match):
    (tmp_path / "bad.png").write_bytes(content)
    with pytest.raises(InputError, match=f"bad.png.*({match})"):
        load_photo(str(tmp_path / "bad.png"))


def test_truncated_jpeg_is_named(tmp_path):
    Image.fromarray((np.random.default_rng(0).random((400, 400, 3)) * 255).astype(np.uint8)).save(tmp_path / "t.jpg")
    data = (tmp_path / "t.jpg").read_bytes()
    (tmp_path / "t.jpg").write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError, match="t.jpg.*(damaged|truncated)"):
        load_photo(str(tmp_path / "t.jpg"))


def test_unsupported_type_missing_and_tiny(tmp_path):
    with pytest.raises(InputError, match="not a supported photo type"):
        load_photo(str(tmp_path / "x.gif"))
    with pytest.raises(InputError, match="not found"):
        load_photo(str(tmp_path / "x.png"))
    Image.fromarray(np.zeros((20, 30, 3), np.uint8)).save(tmp_path / "small.png")
    with pytest.raises(InputError, match="small.png.*30×20"):
        load_photo(str(tmp_path / "small.png"))


# ------------------------------------------------------------------------------ real-world variants of a render

import photo_variants as pv  # noqa: E402


@pytest.fixture(scope="module")
def render(rendered_photos):
    """A rendered fixture photo as uint8 RGB, and its ground-truth mask."""
    item = next(i for i in rendered_photos if i["name"] == "walking_slim_skirt")
    return np.asarray(Image.open(item["photo"]).convert("RGB")), np.asarray(item["mask"], bool)


@pytest.mark.parametrize("orientation", range(1, 9))
def test_every_exif_orientation_reads_upright(tmp_path, render, orientation):
    rgb, _ = render
    up = rgb[:, 100:-60]  # not square, so a missed or wrong turn changes the shape
    path = pv.save_with_orientation(up, str(tmp_path / f"o{orientation}.png"), orientation)
    stored = np.asarray(Image.open(path))
    assert orientation in (1,) or not (stored.shape == up.shape and np.array_equal(stored, up))
    photo = load_photo(path)
    assert photo.info["orientation"] == orientation
    np.testing.assert_array_equal(np.round(photo.rgb * 255).astype(np.uint8), up)


def test_sideways_phone_jpeg_reads_upright(tmp_path, render):
    rgb, _ = render
    path = pv.save_with_orientation(rgb[:, 80:], str(tmp_path / "phone.jpg"), 6, quality=93)
    photo = load_photo(path)
    assert photo.rgb.shape[:2] == rgb[:, 80:].shape[:2]
    assert np.abs(photo.rgb * 255 - rgb[:, 80:]).mean() < 2.0


def test_16_bit_greyscale_png(tmp_path, render):
    rgb, _ = render
    grey = np.asarray(Image.fromarray(rgb).convert("L")).astype(np.uint16) * 257  # 8-bit value v → 16-bit v·257
    Image.fromarray(grey).save(tmp_path / "g16.png")
    assert Image.open(tmp_path / "g16.png").mode.startswith("I")  # Pillow opens it as a 16-bit integer image
    photo = load_photo(str(tmp_path / "g16.png"))
    assert photo.info["bits"] == 16
    np.testing.assert_allclose(photo.rgb[..., 0] * 255, grey / 257.0, atol=0.51)
    assert np.array_equal(photo.rgb[..., 0], photo.rgb[..., 2])


def test_16_bit_rgb_png(tmp_path, render):
    rgb, _ = render
    path = pv.write_png16_rgb(str(tmp_path / "c16.png"), rgb.astype(np.uint16) * 256 + 100)
    photo = load_photo(path)
    assert np.abs(photo.rgb * 255 - rgb).max() <= 1.0


def test_palette_and_greyscale_alpha(tmp_path, render):
    rgb, mask = render
    Image.fromarray(rgb).quantize(256).save(tmp_path / "pal.png")
    assert Image.open(tmp_path / "pal.png").mode == "P"
    photo = load_photo(str(tmp_path / "pal.png"))
    assert photo.rgb.shape == rgb.shape[:2] + (3,) and np.abs(photo.rgb * 255 - rgb).mean() < 4.0
    la = np.dstack([np.asarray(Image.fromarray(rgb).convert("L")), np.where(mask, 255, 0).astype(np.uint8)])
    Image.fromarray(la).save(tmp_path / "la.png")
    photo = load_photo(str(tmp_path / "la.png"))
    assert photo.mask_source == "alpha" and np.array_equal(photo.mask, mask)


def test_cmyk_jpeg(tmp_path, render):
    rgb, _ = render
    Image.fromarray(rgb).convert("CMYK").save(tmp_path / "cmyk.jpg", quality=95)
    assert Image.open(tmp_path / "cmyk.jpg").mode == "CMYK"
    photo = load_photo(str(tmp_path / "cmyk.jpg"))
    assert photo.rgb.shape == rgb.shape[:2] + (3,)
    assert np.abs(photo.rgb * 255 - rgb).mean() < 3.0


def test_display_p3_profile_is_converted_to_srgb(tmp_path, render):
    """The render's colours written as Display P3 numbers with a P3 profile (numpy matrices, a hand-built ICC
    profile) come back as the same sRGB colours; taken as sRGB they would not."""
    rgb, _ = render
    rgb = rgb.copy()
    bars = np.array([[230, 20, 20], [20, 200, 40], [30, 40, 220], [240, 220, 30], [200, 40, 200]], np.uint8)
    rgb[:24] = np.repeat(bars, -(-rgb.shape[1] // len(bars)), axis=0)[: rgb.shape[1]]  # saturated colour bars
    p3 = pv.srgb_to_p3(rgb)
    Image.fromarray(p3).save(tmp_path / "p3.png", icc_profile=pv.display_p3_icc())
    photo = load_photo(str(tmp_path / "p3.png"))
    got = photo.rgb * 255
    err = np.abs(got - rgb)
    raw = np.abs(p3.astype(np.float64) - rgb)
    assert err.mean() < 0.8 and np.percentile(err, 99.9) <= 4.0, (err.mean(), np.percentile(err, 99.9))
    assert raw.mean() > 4 * err.mean() and raw.max() >= 20  # the control: P3 numbers are not sRGB numbers
    assert photo.info["converted_from"].startswith("Display P3")
    # an sRGB profile needs no conversion
    Image.fromarray(rgb).save(tmp_path / "s.png", icc_profile=ImageCms_srgb())
    photo = load_photo(str(tmp_path / "s.png"))
    assert "converted_from" not in photo.info and np.array_equal(np.round(photo.rgb * 255).astype(np.uint8), rgb)


def ImageCms_srgb():  # noqa: N802
    from PIL import ImageCms

    return ImageCms.ImageCmsProfile(ImageCms.createProfile("sRGB")).tobytes()


def test_opaque_and_nearly_opaque_alpha_are_not_masks(tmp_path, render):
    rgb, _ = render
    rgba = np.dstack([rgb, np.full(rgb.shape[:2], 255, np.uint8)])
    Image.fromarray(rgba).save(tmp_path / "opaque.png")
    photo = load_photo(str(tmp_path / "opaque.png"))
    assert photo.mask is None and photo.warnings == []
    rng = np.random.default_rng(2)
    rgba[rng.integers(0, rgb.shape[0], 60), rng.integers(0, rgb.shape[1], 60), 3] = 0  # a few holes
    rgba[:4, :40, 3] = 0
    Image.fromarray(rgba).save(tmp_path / "nearly.png")
    photo = load_photo(str(tmp_path / "nearly.png"))
    assert photo.mask is None
    assert any("transparency of nearly.png was not used" in w and "transparent" in w for w in photo.warnings)


def test_scattered_or_translucent_alpha_is_not_a_mask(tmp_path, render):
    rgb, mask = render
    h, w = mask.shape
    dots = np.zeros((h, w), np.uint8)
    dots[::24, ::24] = 255
    from scipy import ndimage

    dots = (ndimage.binary_dilation(dots > 0, iterations=5) * 255).astype(np.uint8)
    Image.fromarray(np.dstack([rgb, dots])).save(tmp_path / "dots.png")
    photo = load_photo(str(tmp_path / "dots.png"))
    assert photo.mask is None and any("scattered" in w for w in photo.warnings)
    wash = np.where(mask, 255, 100).astype(np.uint8)  # a translucent background, not a cut-out
    Image.fromarray(np.dstack([rgb, wash])).save(tmp_path / "wash.png")
    photo = load_photo(str(tmp_path / "wash.png"))
    assert photo.mask is None and any("half-transparent" in w for w in photo.warnings)


def test_mask_files_that_are_not_masks(tmp_path, render):
    rgb, mask = render
    Image.fromarray(rgb).save(tmp_path / "p.png")
    Image.fromarray(np.asarray(Image.fromarray(rgb).convert("L"))).save(tmp_path / "p_mask.png")  # a photo
    photo = load_photo(str(tmp_path / "p.png"))
    assert photo.mask is None and any("p_mask.png was ignored: it is not black and white" in w for w in photo.warnings)
    Image.fromarray(np.zeros(mask.shape, np.uint8)).save(tmp_path / "p_mask.png")
    assert any("empty" in w for w in load_photo(str(tmp_path / "p.png")).warnings)
    Image.fromarray(np.where(mask, 255, 0).astype(np.uint8)).save(tmp_path / "p_mask.png")
    photo = load_photo(str(tmp_path / "p.png"))
    assert photo.mask_source == "file" and np.array_equal(photo.mask, mask) and photo.warnings == []


def test_huge_jpeg_is_read_at_a_reduced_scale_with_its_mask(tmp_path):
    """A JPEG over 16 MP is decoded at half size (the decoder's DCT scaling); its full-size mask file is checked
    against the file's size and scaled with it."""
    w, h = 5200, 3400
    yy, xx = np.mgrid[0:h, 0:w]
    rgb = np.stack([(xx * 255 // w), (yy * 255 // h), np.full((h, w), 90)], -1).astype(np.uint8)
    mask = (np.abs(xx - w / 2) < 600) & (np.abs(yy - h / 2) < 1400)
    Image.fromarray(rgb).save(tmp_path / "big.jpg", quality=90)
    Image.fromarray(np.where(mask, 255, 0).astype(np.uint8)).save(tmp_path / "big_mask.png")
    photo = load_photo(str(tmp_path / "big.jpg"))
    assert photo.rgb.shape == (h // 2, w // 2, 3) and photo.info["size"] == [w, h]
    assert np.abs(photo.rgb * 255 - rgb[1::2, 1::2]).mean() < 3.0  # the same picture, half the size
    assert photo.mask_source == "file" and photo.mask.shape == (h // 2, w // 2)
    assert (photo.mask == mask[::2, ::2]).mean() > 0.999
