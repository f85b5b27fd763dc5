"""Pictures of the finished character's texture for people to look at: photo | character in the photo pose from the
photo camera | the rest pose (A) from the front | from behind | from the left | the back of the head, close up.
Everything goes through the product's own stages (reconstruct, rig, decimate, UV atlas, bake at the defaults);
the views are unlit renders of the baked texture by the test suite's own renderer.

Run:  .venv/bin/python tools/preview_texture.py --out DIR PHOTO [PHOTO ...]

Writes ``DIR/<photo stem>.png`` and prints the texture numbers. A development tool: never shipped.
"""

import argparse
import os
import sys
import time

import numpy as np

import core_package  # noqa: E402  (tools/: the core as a package, without bpy)

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "tests", "fixtures"))


def render_textured(verts, faces, loop_uvs, texture, camera, H, W, background=(0.25, 0.25, 0.28)):
    """Unlit render of a UV-textured mesh (camera frame) through ``camera``: the test suite's own renderer
    (tests/fixtures/builtin_eval.render_texture: skimage scan conversion, scipy texel lookup)."""
    from builtin_eval import camera_matrix, ours_to_opencv, render_texture

    img, cov = render_texture(ours_to_opencv(verts), faces, loop_uvs, texture, camera_matrix(camera), H, W)
    img[~cov] = background
    return img


def _look(verts, yaw_deg, H, W, fill=0.9, target=None, height=None):
    """Camera-frame copy of body-frame ``verts`` (Y up, facing +Z) seen from ``yaw_deg`` (0 = the front), and a
    camera that frames them (``target``/``height``: frame that point/extent instead of the whole mesh)."""
    from character_from_photo.geometry.camera import default_camera

    a = np.deg2rad(yaw_deg)
    R = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
    lo, hi = np.percentile(verts, [0.5, 99.5], axis=0)   # robust to a stray spike
    c = (lo + hi) / 2 if target is None else np.asarray(target, float)
    h = (hi[1] - lo[1]) if height is None else height
    cam = default_camera(W, H)
    dist = cam["focal_px"] * h / (fill * H)
    v = (verts - c) @ R.T
    v[:, 2] -= dist
    return v, cam


def preview(photo_path, out_path, size=512):
    core_package.install()
    from PIL import Image
    from character_from_photo.inference.builtin.path import character_from_builtin, reconstruct_builtin
    from character_from_photo.inference.photo.person import detect_person
    from character_from_photo.inference.photo.load import load_photo
    from character_from_photo.texturing.character import texture_character

    photo = load_photo(photo_path)
    t0 = time.perf_counter()
    person = detect_person(photo)
    rec = reconstruct_builtin(photo, person)
    t1 = time.perf_counter()
    ch = texture_character(character_from_builtin(rec), sampler=rec.texture_sampler,
                           sampler_verts=rec.texture_sampler_verts)
    t2 = time.perf_counter()
    H = size
    Hp, Wp = photo.rgb.shape[:2]
    Wph = int(round(Wp * H / Hp))
    ph = np.asarray(Image.fromarray((np.clip(photo.rgb, 0, 1) * 255).astype(np.uint8)).resize((Wph, H)),
                    float) / 255
    posed = rec.texture_sampler_verts(ch)
    from character_from_photo.geometry.camera import scaled_camera
    cam = scaled_camera(rec.camera, Wph, H)
    panels = [ph, render_textured(posed, ch.faces, ch.loop_uvs, ch.texture, cam, H, Wph)]
    Wv = int(0.55 * H)
    for yaw in (0.0, 180.0, 90.0):
        v, c = _look(ch.rest_verts, yaw, H, Wv)
        panels.append(render_textured(v, ch.faces, ch.loop_uvs, ch.texture, c, H, Wv))
    names = list(ch.joint_names)
    head = ch.rest_joints[names.index("head")] + [0, 0.08, 0]
    close = []
    for yaw in (0.0, 180.0):   # close-ups: the face, the back of the head, stacked in one column
        v, c = _look(ch.rest_verts, yaw, H // 2, Wv, target=head, height=0.32)
        close.append(render_textured(v, ch.faces, ch.loop_uvs, ch.texture, c, H // 2, Wv))
    close.append(np.full((H - 2 * (H // 2), Wv, 3), 0.25))
    top = panels + [np.concatenate(close, 0)]
    strip = np.concatenate(top, axis=1)
    Image.fromarray(np.clip(strip * 255 + 0.5, 0, 255).astype(np.uint8)).save(out_path)
    n = rec.numbers
    print(f"{os.path.basename(out_path)}: reconstruction {t1 - t0:.1f} s, texturing {t2 - t1:.1f} s "
          f"(texture stage {n.get('texture_seconds', 0):.2f} s); "
          + ", ".join(f"{k} {v:.2f}" for k, v in n.items() if k.endswith("fraction") and isinstance(v, float)),
          flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("photos", nargs="+")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    for p in args.photos:
        name = os.path.splitext(os.path.basename(p))[0][:40]
        try:
            preview(p, os.path.join(args.out, f"{name}.png"), args.size)
        except Exception as err:  # a development tool: report and go on with the next photo
            print(f"{name}: FAILED {type(err).__name__}: {err}", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
