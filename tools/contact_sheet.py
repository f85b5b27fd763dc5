#!/usr/bin/env python3
"""Contact sheets of the whole job over a folder of photos: for people to look at, beside the self-check's numbers.

    .venv/bin/python tools/contact_sheet.py FOLDER OUT [--texture 1024] [--faces 40000] [--per-sheet 4]
                                            [--reuse] [--only STEM ...]

1. Runs the shipped batch (``tools/charphoto``, i.e. ``batch.py`` in headless Blender) over FOLDER into
   ``OUT/results/<stem>/`` (.blend + report.json), printing its one line per photo.
2. Opens each .blend in a second headless Blender process and renders the character in its rest pose from the
   front, the back and its left side (Workbench, texture colours, orthographic, framed on the skeleton so a
   spike shows as a spike rather than shrinking the body to a dot) into ``OUT/views/<stem>_{front,back,side}.png``.
3. Writes ``OUT/sheet_NN.png`` (one row per photo: the photo as the job read it, the three views, and the
   self-check's verdict, numbers and warnings), ``OUT/summary.md`` and ``OUT/summary.csv``.

``--reuse`` skips step 1 for photos that already have results (re-renders and re-composes only).
"""

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VIEW_PX = 360
VIEWS = ("front", "back", "side")
PHOTO_EXT = (".png", ".jpg", ".jpeg", ".webp", ".tif", ".tiff")
VERDICT_COLOUR = {"good": (40, 140, 60), "usable": (200, 140, 0), "poor": (190, 30, 30), "failed": (90, 90, 90)}


# ------------------------------------------------------------------------------------------ step 1: batch


def _blender_env():
    home = tempfile.mkdtemp(prefix="charphoto-sheet-home-")
    env = dict(os.environ)
    for var in ("BLENDER_USER_CONFIG", "BLENDER_USER_SCRIPTS", "BLENDER_USER_EXTENSIONS", "BLENDER_USER_DATAFILES"):
        env[var] = os.path.join(home, var.lower())
    return env


def photos_in(folder, only=None):
    names = sorted(n for n in os.listdir(folder)
                   if os.path.splitext(n)[1].lower() in PHOTO_EXT and not os.path.splitext(n)[0].endswith("_mask")
                   and not n.startswith("."))
    if only:
        names = [n for n in names if os.path.splitext(n)[0] in only or n in only]
    return [os.path.join(folder, n) for n in names]


def run_batch(photos, results, texture, faces, python):
    """One batch process per photo list (a folder of links), so --only and --reuse can pick photos."""
    os.makedirs(results, exist_ok=True)
    src = tempfile.mkdtemp(prefix="charphoto-sheet-src-")
    for p in photos:
        os.symlink(os.path.abspath(p), os.path.join(src, os.path.basename(p)))
        m = os.path.splitext(p)[0] + "_mask.png"
        if os.path.isfile(m):
            os.symlink(os.path.abspath(m), os.path.join(src, os.path.basename(m)))
    cmd = [os.path.join(ROOT, "tools", "charphoto"), "--input", src, "--output", results, "--format", "blend",
           "--texture", str(texture), "--faces", str(faces), "--no-preview"]
    env = dict(os.environ, CHARPHOTO_PYTHON=python)
    lines = {}
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env) as proc:
        for line in proc.stdout:
            print(line.rstrip(), flush=True)
            for p in photos:
                name = os.path.basename(p)
                if line.startswith((f"ok {name} ", f"FAILED {name} ", f"FAILED {name}:")):
                    lines[name] = line.strip()
    for name in os.listdir(src):
        os.remove(os.path.join(src, name))
    os.rmdir(src)
    return lines


# ------------------------------------------------------------------------------------------ step 2: views (bpy)


def render_views(results, views_dir, stems):
    """In a Blender process: rest-pose renders of each result's .blend (front, back, left side)."""
    import bpy
    import numpy as np
    from mathutils import Matrix, Vector

    os.makedirs(views_dir, exist_ok=True)
    for stem in stems:
        blend = os.path.join(results, stem, f"{stem}.blend")
        if not os.path.isfile(blend):
            continue
        bpy.ops.wm.open_mainfile(filepath=blend)
        scene = bpy.context.scene
        arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
        mesh = next(o for o in arm.children if o.type == "MESH")
        deps = bpy.context.evaluated_depsgraph_get()
        ev = mesh.evaluated_get(deps)
        me = ev.to_mesh()
        co = np.empty(len(me.vertices) * 3)
        me.vertices.foreach_get("co", co)
        ev.to_mesh_clear()
        M = np.array(mesh.matrix_world)
        co = co.reshape(-1, 3) @ M[:3, :3].T + M[:3, 3]
        A = np.array(arm.matrix_world)
        bones = np.array([list(b.head_local) + list(b.tail_local) for b in arm.data.bones]).reshape(-1, 3)
        bones = bones @ A[:3, :3].T + A[:3, 3]
        # framed on the skeleton (+ 1 m), so spikes show without shrinking the body to a dot
        lo = np.maximum(co.min(0), bones.min(0) - 1.0)
        hi = np.minimum(co.max(0), bones.max(0) + 1.0)
        lo, hi = np.minimum(lo, bones.min(0) - 0.1), np.maximum(hi, bones.max(0) + 0.1)
        centre, size = (lo + hi) / 2, hi - lo
        scene.render.engine = "BLENDER_WORKBENCH"
        sh = scene.display.shading
        sh.light, sh.color_type, sh.show_cavity, sh.cavity_type = "FLAT", "TEXTURE", True, "BOTH"
        sh.show_shadows = False
        scene.display.render_aa = "8"
        scene.display_settings.display_device = "sRGB"
        scene.view_settings.view_transform = "Standard"
        world = scene.world or bpy.data.worlds.new("Sheet World")
        world.color = (0.8, 0.8, 0.82)
        scene.world = world
        scene.render.resolution_x = scene.render.resolution_y = VIEW_PX
        scene.render.resolution_percentage = 100
        scene.render.film_transparent = False
        scene.render.image_settings.file_format = "PNG"
        for o in bpy.data.objects:
            if o.type == "CAMERA":
                o.hide_render = True
        data = bpy.data.cameras.new("Sheet Camera")
        data.type = "ORTHO"
        data.clip_start, data.clip_end = 0.01, 100.0
        cam = bpy.data.objects.new("Sheet Camera", data)
        scene.collection.objects.link(cam)
        scene.camera = cam
        for view in VIEWS:
            if view == "side":  # from the character's left (+X in Blender), looking along -X, up +Z
                data.ortho_scale = float(max(size[2], size[1]) * 1.08)
                loc = Vector((centre[0] + size[0] + 10.0, centre[1], centre[2]))
                rot = Matrix(((0, 0, 1), (1, 0, 0), (0, 1, 0)))
            else:
                data.ortho_scale = float(max(size[2], size[0]) * 1.08)
                sign = 1.0 if view == "back" else -1.0
                loc = Vector((centre[0], centre[1] + sign * (size[1] + 10.0), centre[2]))
                rot = (Matrix(((-1, 0, 0), (0, 0, 1), (0, 1, 0))) if view == "back"
                       else Matrix(((1, 0, 0), (0, 0, -1), (0, 1, 0))))
            cam.matrix_world = Matrix.Translation(loc) @ rot.to_4x4()
            scene.render.filepath = os.path.join(views_dir, f"{stem}_{view}.png")
            bpy.ops.render.render(write_still=True)
        print(f"views {stem}", flush=True)


def run_views(results, views_dir, stems, python):
    cmd = [python, os.path.abspath(__file__), "--render-views", results, views_dir, *stems]
    proc = subprocess.run(cmd, env=_blender_env(), capture_output=True, text=True)
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-3000:])
        raise SystemExit("rendering the views failed")


# ------------------------------------------------------------------------------------------ step 3: sheets


def _row_numbers(report):
    q = (report or {}).get("quality") or {}
    n = q.get("numbers", {})
    return {
        "verdict": q.get("verdict", "failed" if report is None else "?"),
        "iou": n.get("silhouette_iou"),
        "far_pct": n.get("far_pct"),
        "edge_p999_cm": None if n.get("edge_p999_m") is None else 100.0 * n["edge_p999_m"],
        "width_ratio": n.get("width_ratio"),
        "max_bone_m": n.get("max_bone_distance_m"),
        "stretched_pct": n.get("stretched_pct"),
        "spikes": n.get("spikes"),
        "landmark_pct": n.get("landmark_error_pct"),
        "seconds": (report or {}).get("total_seconds"),
    }


def _fmt(v, spec):
    return "–" if v is None else format(v, spec)


def _font(size):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1
        return ImageFont.load_default()


def _wrap(draw, text, font, width):
    words, lines, cur = text.split(), [], ""
    for w in words:
        nxt = (cur + " " + w).strip()
        if draw.textlength(nxt, font=font) > width and cur:
            lines.append(cur)
            cur = w
        else:
            cur = nxt
    if cur:
        lines.append(cur)
    return lines


def compose_row(photo, stem, report, line, views_dir, text_w=560):
    from PIL import Image, ImageDraw

    sys.path.insert(0, os.path.join(ROOT, "tools"))
    import core_package

    core_package.install()
    from character_from_photo.inference.photo.load import load_photo

    h = VIEW_PX
    panels = []
    try:
        rgb = load_photo(photo).rgb
        im = Image.fromarray((rgb * 255 + 0.5).clip(0, 255).astype("uint8"))
    except Exception as err:  # the sheet still shows the row
        im = Image.new("RGB", (h * 2 // 3, h), (60, 60, 60))
        ImageDraw.Draw(im).text((8, 8), f"unreadable: {err}"[:40], fill=(255, 255, 255))
    panels.append(im.resize((max(1, round(im.width * h / im.height)), h)))
    for view in VIEWS:
        p = os.path.join(views_dir, f"{stem}_{view}.png")
        panels.append(Image.open(p).convert("RGB") if os.path.isfile(p) else Image.new("RGB", (h, h), (40, 40, 40)))
    row = Image.new("RGB", (sum(p.width for p in panels) + text_w, h), (255, 255, 255))
    x = 0
    for p in panels:
        row.paste(p, (x, 0))
        x += p.width
    d = ImageDraw.Draw(row)
    n = _row_numbers(report)
    big, small = _font(22), _font(14)
    d.text((x + 10, 6), f"{stem[:40]}", fill=(0, 0, 0), font=small)
    d.text((x + 10, 26), n["verdict"].upper(), fill=VERDICT_COLOUR.get(n["verdict"], (0, 0, 0)), font=big)
    y = 56
    stats = (f"IoU {_fmt(n['iou'], '.3f')}   far>30cm {_fmt(n['far_pct'], '.2f')}%   "
             f"edge p99.9 {_fmt(n['edge_p999_cm'], '.1f')} cm   width {_fmt(n['width_ratio'], '.2f')}x",
             f"max from bone {_fmt(n['max_bone_m'], '.2f')} m   stretched {_fmt(n['stretched_pct'], '.2f')}%   "
             f"spikes {_fmt(n['spikes'], 'd')}   joints off {_fmt(n['landmark_pct'], '.1f')}%   "
             f"{_fmt(n['seconds'], '.0f')} s")
    for s in stats:
        d.text((x + 10, y), s, fill=(0, 0, 0), font=small)
        y += 18
    msgs = (report or {}).get("warnings", []) if report is not None else [line or "no result"]
    for msg in msgs:
        for ln in _wrap(d, "- " + msg, small, text_w - 20):
            if y > h - 16:
                break
            d.text((x + 10, y), ln, fill=(70, 70, 70), font=small)
            y += 16
    return row


def write_sheets(rows, out, per_sheet):
    from PIL import Image

    paths = []
    for k in range(0, len(rows), per_sheet):
        chunk = rows[k:k + per_sheet]
        width = max(r.width for r in chunk)
        sheet = Image.new("RGB", (width, sum(r.height + 6 for r in chunk)), (200, 200, 200))
        y = 0
        for r in chunk:
            sheet.paste(r, (0, y))
            y += r.height + 6
        path = os.path.join(out, f"sheet_{k // per_sheet + 1:02d}.png")
        sheet.save(path)
        paths.append(path)
    return paths


def write_summary(entries, out):
    cols = ("photo", "verdict", "iou", "far_pct", "edge_p999_cm", "width_ratio", "max_bone_m", "stretched_pct",
            "spikes", "landmark_pct", "seconds")
    with open(os.path.join(out, "summary.csv"), "w", newline="", encoding="utf-8") as f:
        wr = csv.writer(f)
        wr.writerow(cols + ("warnings",))
        for name, report, line in entries:
            n = _row_numbers(report)
            warn = " | ".join(report["warnings"]) if report is not None else (line or "")
            wr.writerow([name] + [n[c] if n[c] is not None else "" for c in cols[1:]] + [warn])
    md = ["| photo | verdict | IoU | far>30cm % | edge p99.9 cm | width × | max from bone m | warnings |",
          "|---|---|---|---|---|---|---|---|"]
    for name, report, line in entries:
        n = _row_numbers(report)
        warn = "; ".join(report["warnings"]) if report is not None else (line or "")
        md.append(f"| {name} | {n['verdict']} | {_fmt(n['iou'], '.3f')} | {_fmt(n['far_pct'], '.2f')} | "
                  f"{_fmt(n['edge_p999_cm'], '.1f')} | {_fmt(n['width_ratio'], '.2f')} | {_fmt(n['max_bone_m'], '.2f')} | "
                  f"{warn.replace('|', '/')} |")
    counts = {}
    for _, report, _ in entries:
        v = _row_numbers(report)["verdict"]
        counts[v] = counts.get(v, 0) + 1
    md.append("")
    md.append("verdicts: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    with open(os.path.join(out, "summary.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(md) + "\n")
    return "\n".join(md)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--render-views":
        render_views(argv[1], argv[2], argv[3:])
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder")
    ap.add_argument("out")
    ap.add_argument("--texture", type=int, default=1024)
    ap.add_argument("--faces", type=int, default=40000)
    ap.add_argument("--per-sheet", type=int, default=4)
    ap.add_argument("--reuse", action="store_true", help="keep earlier results; run the batch only for the rest")
    ap.add_argument("--only", nargs="*", help="photo stems (or names) to include")
    ap.add_argument("--python", default=os.path.join(ROOT, ".venv", "bin", "python"), help="a Python with bpy")
    args = ap.parse_args(argv)
    out = os.path.abspath(args.out)
    results, views_dir = os.path.join(out, "results"), os.path.join(out, "views")
    os.makedirs(out, exist_ok=True)
    photos = photos_in(args.folder, args.only)
    if not photos:
        raise SystemExit(f"no photos in {args.folder}")
    lines_path = os.path.join(out, "batch_lines.json")
    lines = json.load(open(lines_path)) if args.reuse and os.path.isfile(lines_path) else {}
    todo = [p for p in photos if not (args.reuse and os.path.basename(p) in lines)]
    t0 = time.perf_counter()
    if todo:
        lines.update(run_batch(todo, results, args.texture, args.faces, args.python))
        with open(lines_path, "w") as f:
            json.dump(lines, f, indent=1)
    t1 = time.perf_counter()
    stems = [os.path.splitext(os.path.basename(p))[0] for p in photos]
    run_views(results, views_dir, stems, args.python)
    entries, rows = [], []
    for photo, stem in zip(photos, stems):
        rp = os.path.join(results, stem, "report.json")
        line = lines.get(os.path.basename(photo), "")
        report = json.load(open(rp)) if os.path.isfile(rp) and line.startswith("ok ") else None
        entries.append((os.path.basename(photo), report, line))
        rows.append(compose_row(photo, stem, report, line, views_dir))
    sheets = write_sheets(rows, out, args.per_sheet)
    table = write_summary(entries, out)
    print(table)
    print(f"batch {t1 - t0:.0f} s, views + sheets {time.perf_counter() - t1:.0f} s; "
          f"{len(sheets)} sheet(s) and summary.md/.csv in {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
