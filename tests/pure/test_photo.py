"""Photo loading: masks from alpha or a sibling file, orientation, and messages that name the file."""

import numpy as np
import pytest
from PIL import Image

from character_from_photo.errors import InputError
from character_from_photo.inference.photo import load_photo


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


def test_mask_of_another_size_is_refused(tmp_path):
    Image.fromarray(_person_rgba()[..., :3]).save(tmp_path / "p.png")
    Image.fromarray(np.zeros((10, 10), np.uint8)).save(tmp_path / "p_mask.png")
    with pytest.raises(InputError, match="p_mask.png.*must match"):
        load_photo(str(tmp_path / "p.png"))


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
