"""Benchmark: weight transfer onto a 100 k-vertex clothed mesh (target ≤ 2 s) and the Blender build of a
50 k-vertex character (target ≤ 2 s), on the synthetic SMPL body of the tests.

Run: .venv/bin/python tools/bench_rigging.py   (or .venv52/bin/python, .venv53/bin/python for Blender 5.x); prints both.
"""

import sys
import time
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
import core_package  # noqa: E402  (tools/: the core as a package, without bpy)
sys.path.insert(0, str(ROOT / "tests" / "fixtures"))
PKG = "character_from_photo"
core_package.install()

import synthetic_smpl  # noqa: E402
from character_from_photo.rigging.body import smpl
from character_from_photo.rigging import unpose, weights  # noqa: E402
from character_from_photo.geometry.rotations import rodrigues  # noqa: E402
from character_from_photo.rigging.character import Character  # noqa: E402


def best_of(n, fn):
    times, out = [], None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main():
    model = smpl.SMPLModel.load(synthetic_smpl.cached_smpl(ROOT / "build" / "test-fixtures")[0])
    rng = np.random.default_rng(0)
    R = rodrigues(rng.normal(0, 0.25, (24, 3)))
    posed = model.forward(rng.normal(0, 1, 10), R)

    mesh = trimesh.Trimesh(posed.verts, model.faces, process=False).subdivide().subdivide()
    clothed = mesh.vertices + 0.012 * mesh.vertex_normals
    t, skin = best_of(3, lambda: weights.transfer_weights(posed.verts, model.faces, model.weights, model.parents,
                                                            clothed, mesh.faces))
    print(f"weight transfer (SMPL, 24 joints): {len(clothed)} vertices, {len(mesh.faces)} faces: {t:.2f} s (target 2 s)")
    if (ROOT / "assets" / "anny").is_dir() and (ROOT / "rigging" / "body" / "anny.py").exists():
        from character_from_photo.rigging.body import anny

        am = anny.load_anny()
        ap = am.forward(am.zero_shape(), rodrigues(rng.normal(0, 0.1, (am.n_joints, 3))))
        big = trimesh.Trimesh(ap.verts, am.faces, process=False).subdivide().subdivide()
        big = trimesh.Trimesh(big.vertices + 0.012 * big.vertex_normals, big.faces[:200000], process=False)
        big.remove_unreferenced_vertices()
        t, _ = best_of(3, lambda: weights.transfer_weights(ap.verts, am.faces, am.weights, am.parents,
                                                             big.vertices, big.faces))
        print(f"weight transfer (Anny, {am.n_joints} joints): {len(big.vertices)} vertices, {len(big.faces)} faces: "
              f"{t:.2f} s (target 2 s)")

    import bpy  # noqa: E402  (only the second half needs Blender)

    from character_from_photo.scene import build

    sphere = trimesh.creation.uv_sphere(radius=1.0, count=[160, 160])
    v = sphere.vertices * [0.25, 0.9, 0.12] + posed.joints[0]
    skin50 = weights.transfer_weights(posed.verts, model.faces, model.weights, model.parents, v, sphere.faces)
    rest = unpose.rest_pose_rotations(model, None, "A")
    ch = Character(name="Bench", rest_verts=v, faces=sphere.faces.astype(np.int32), joint_names=list(model.joint_names),
                   parents=model.parents, rest_joints=model.forward(None, rest).joints,
                   skin_indices=skin50.indices, skin_weights=skin50.weights,
                   loop_uvs=rng.random((len(sphere.faces), 3, 2)).astype(np.float32),
                   photo_pose=R, photo_translation=np.zeros(3), metadata={"body_model": "smpl"})

    def run():
        bpy.ops.wm.read_homefile(use_empty=True)
        return build.build_character(ch, bpy.context)

    t, _ = best_of(3, run)
    print(f"Blender {bpy.app.version_string} build: {len(v)} vertices, {len(sphere.faces)} faces: {t:.2f} s (target 2 s)")


if __name__ == "__main__":
    main()
