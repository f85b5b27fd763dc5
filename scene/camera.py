"""A Blender camera that sees the character as the photo did, with the photo as its background image.

The core's camera convention (``Character.camera``): a pinhole camera in the body model's frame (metres,
Y up) of the character *in its photo pose*, as a dict with
``width``, ``height`` (photo pixels), ``focal_px``, optional ``cx``, ``cy`` (principal point, pixels;
default the centre), ``R`` (3×3) and ``t`` (3,) mapping a body-frame point X to OpenCV camera
coordinates ``R @ X + t`` (x right, y down, z forward). Without ``R``/``t`` the body frame *is* the
camera's frame (camera at the origin looking down -Z, Y up: the built-in path's convention), i.e.
``R = diag(1, -1, -1)``, ``t = 0``.
"""

import os

import bpy
import numpy as np
from mathutils import Matrix

from .axes import BLENDER_FROM_BODY as Y_UP_TO_Z_UP
# Blender camera axes (x right, y up, looking down -z) → OpenCV camera axes (x right, y down, z forward)
BLENDER_CAM_TO_CV = np.diag([1.0, -1.0, -1.0])


def camera_matrix_world(camera):
    """4×4 camera-to-world matrix in Blender's frame for a core camera dict."""
    R = np.asarray(camera.get("R", np.diag([1.0, -1.0, -1.0])), dtype=np.float64)
    t = np.asarray(camera.get("t", np.zeros(3)), dtype=np.float64)
    M = np.eye(4)
    M[:3, :3] = Y_UP_TO_Z_UP @ R.T @ BLENDER_CAM_TO_CV
    M[:3, 3] = -Y_UP_TO_Z_UP @ R.T @ t
    return M


def configure_camera_data(cam_data, camera):
    """Lens, sensor fit and shift of a Blender camera so it projects like the photo's camera."""
    w, h = float(camera["width"]), float(camera["height"])
    f = float(camera["focal_px"])
    cx, cy = float(camera.get("cx", w / 2)), float(camera.get("cy", h / 2))
    cam_data.type = "PERSP"
    cam_data.sensor_fit = "HORIZONTAL" if w >= h else "VERTICAL"
    size = max(w, h)
    cam_data.sensor_width = cam_data.sensor_height = 36.0
    cam_data.lens = f * 36.0 / size
    cam_data.shift_x = -(cx - w / 2) / size
    cam_data.shift_y = (cy - h / 2) / size
    cam_data.clip_start = 0.01
    cam_data.clip_end = 1000.0


def photo_background_image(photo_path, max_side=2048):
    """The photo as the camera's background: an upright copy (EXIF orientation applied, colours in sRGB, at most
    ``max_side`` px) read by the same code as the reconstruction, packed into the .blend so it travels with the
    file. Blender itself ignores EXIF orientation, and a linked file is lost when the folder moves.
    Returns (image, '') or (None, the reason it cannot be read)."""
    from ..errors import InputError
    from ..inference.photo.load import upright_image

    try:
        pic = upright_image(photo_path, max_side=max_side).convert("RGBA")
    except (InputError, OSError) as err:
        return None, str(err).rstrip(".")
    w, h = pic.size
    stem = os.path.splitext(os.path.basename(photo_path))[0]
    img = bpy.data.images.new(f"{stem} (photo)", w, h, alpha=False)
    px = np.asarray(pic, dtype=np.float32)[::-1] * np.float32(1.0 / 255.0)  # Blender's rows start at the bottom
    img.pixels.foreach_set(px.ravel())
    img.pack()
    img["charphoto_source"] = os.path.abspath(photo_path)
    return img, ""


def show_photo(cam_data, photo_path):
    """Show the photo as the camera's background image. Returns '' or, when the file cannot be read, a warning
    naming it (the camera is still usable; only the background is missing)."""
    if not os.path.isfile(photo_path):
        return f"The photo camera has no background image: {photo_path} is not there any more."
    img, reason = photo_background_image(photo_path)
    if img is None:
        return f"The photo camera has no background image: {photo_path} cannot be read ({reason})."
    cam_data.show_background_images = True
    bg = cam_data.background_images.new()
    bg.image = img
    bg.frame_method = "FIT"
    bg.alpha = 0.6
    return ""


def add_photo_camera(camera, collection, parent=None, photo_path=None, name="Photo Camera", warnings=None):
    """Create the photo camera in ``collection`` (parented to ``parent`` so it moves with the character).

    A photo that cannot be read adds a warning to the list ``warnings`` (when given) instead of the background.
    """
    data = bpy.data.cameras.new(name)
    configure_camera_data(data, camera)
    obj = bpy.data.objects.new(name, data)
    collection.objects.link(obj)
    # the core frame is the armature's local frame, so relative to the armature the matrix is the same
    local = Matrix(camera_matrix_world(camera).tolist())
    if parent is not None:
        obj.parent = parent
        obj.matrix_parent_inverse = Matrix.Identity(4)
    obj.matrix_basis = local
    if photo_path:
        warning = show_photo(data, photo_path)
        if warning and warnings is not None:
            warnings.append(warning)
    obj["charphoto_photo_camera"] = True
    return obj


def set_render_size_to_photo(scene, camera):
    """The photo's aspect is the camera's: the scene renders at the photo's size (capped at 2048 px)."""
    w, h = int(camera["width"]), int(camera["height"])
    s = min(1.0, 2048.0 / max(w, h))
    scene.render.resolution_x = max(1, round(w * s))
    scene.render.resolution_y = max(1, round(h * s))
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
