"""The photo camera of the built-in path, shared by the fit, the surface and the texture.

The body is placed directly in the *camera* frame, in the body model's axes: metres, Y up, the camera at the
origin looking down -Z (a person facing the camera faces +Z, like Anny's rest pose). A photo pixel (u, v), pixel j
spanning [j, j+1), sees ``u = cx + f·X/(-Z)``, ``v = cy - f·Y/(-Z)`` (:func:`project`). The focal length is a guess
(``FOCAL_FRACTION`` × the photo's long side, a typical phone's main camera) unless the caller knows it; the distance
then follows from the person's size, so a reconstruction is exact up to the one unobservable monocular scale.
"""

import numpy as np

FOCAL_FRACTION = 0.9  # focal length / long side of the photo (≈ 30 mm full-frame equivalent on the long side)


def default_camera(width, height, focal_px=None):
    """The photo camera for a photo of width×height pixels (focal length: ``focal_px`` or the default guess)."""
    f = float(focal_px) if focal_px else FOCAL_FRACTION * max(width, height)
    return {"type": "perspective", "focal_px": f, "cx": width / 2.0, "cy": height / 2.0,
            "width": int(width), "height": int(height),
            "frame": "camera at the origin looking down -Z, Y up (body-model axes), metres",
            "world_to_camera": np.eye(4).tolist()}


def project(points, camera):
    """Photo pixels (…×2) and depth in front of the camera (…) of points (…×3) for any pinhole camera dict.

    Without ``R``/``t`` the points are in the camera frame above (the built-in path's). With them (a learned
    character's camera, ``scene/camera.py``'s convention), ``R @ X + t`` maps a body-frame point to OpenCV camera
    axes (x right, y down, z forward) first. The principal point defaults to the photo's centre."""
    p = np.asarray(points, dtype=np.float64)
    f = camera["focal_px"]
    cx = camera["cx"] if "cx" in camera else camera["width"] / 2.0
    cy = camera["cy"] if "cy" in camera else camera["height"] / 2.0
    if "R" in camera or "t" in camera:
        c = p @ np.asarray(camera.get("R", np.diag([1.0, -1.0, -1.0])), dtype=np.float64).T
        c = c + np.asarray(camera.get("t", np.zeros(3)), dtype=np.float64)
        z = np.maximum(c[..., 2], 1e-6)
        return np.stack([cx + f * c[..., 0] / z, cy + f * c[..., 1] / z], axis=-1), z
    z = np.maximum(-p[..., 2], 1e-6)
    uv = np.stack([cx + f * p[..., 0] / z, cy - f * p[..., 1] / z], axis=-1)
    return uv, z


def unproject_offset(duv, depth, camera):
    """Camera-frame offsets (…×3, in the image plane) that move a point at ``depth`` by ``duv`` pixels."""
    s = np.asarray(depth, dtype=np.float64)[..., None] / camera["focal_px"]
    d = np.asarray(duv, dtype=np.float64)
    return np.concatenate([d[..., :1] * s, -d[..., 1:2] * s, np.zeros_like(d[..., :1])], axis=-1)


def scaled_camera(camera, width, height):
    """The same camera for a raster of ``width``×``height`` pixels over the same view (a working-resolution copy)."""
    sx, sy = width / camera["width"], height / camera["height"]
    cam = dict(camera)
    cam.update(focal_px=camera["focal_px"] * sx, cx=camera["cx"] * sx, cy=camera["cy"] * sy,
               width=int(width), height=int(height))
    return cam
