"""The bad-input campaign: many broken inputs, generated from one fixed seed, each run the way a user meets it,
and each must end with one clear message (a sentence, one line, never an internal error or a traceback), nothing
written into the output folder and nothing left in the temporary folders (the system's and the extension's
staging folder).

- photos, through the batch (``run_photos`` in this process): every supported format truncated at random
  offsets, corrupt headers, zero-size files, 1×1 images, 40000×40000 headers (decompression bombs), wrong
  extensions, non-ASCII and very long names;
- SMPL files (the learned path through the batch): wrong keys and shapes, a pickle that tries to import ``os``;
- learned models (the batch): ONNX files with the wrong inputs;
- motion files (Apply Mocap on a character): hypothesis-generated mutations of a valid BVH (seeded, derandomised),
  NaN and huge values, 10,000 joints (deep and wide), a missing MOTION block.

The counts are printed (``-s``) and recorded in ``CAMPAIGN`` for the last test, which checks them."""

import io
import os
import pickle
import shutil
import struct
import tempfile
import zlib
from pathlib import Path

import bpy
import numpy as np
import pytest

import onnx  # noqa: F401
from extension_modules import ext_module

import hypothesis  # noqa: E402  (requirements/dev-common.txt: the campaign must not skip itself silently)
from hypothesis import HealthCheck, given, seed, settings, strategies as st  # noqa: E402

SEED = 26
CAMPAIGN = {"tried": 0, "clear": 0, "nothing_written": 0, "no_traceback": 0, "failures": []}


@pytest.fixture(autouse=True)
def private_temp(tmp_path_factory, monkeypatch):
    """The system temporary folder, as this process sees it, is a private one for the campaign: anything left
    there is the case's own (other processes on the machine use the real one)."""
    folder = tmp_path_factory.mktemp("system-temp")
    monkeypatch.setattr(tempfile, "tempdir", str(folder))
    return folder


def _temp_state(addon):
    jobs = bpy.utils.extension_path_user(addon.__name__, path="jobs")
    staged = sorted(os.listdir(jobs)) if os.path.isdir(jobs) else []
    return set(os.listdir(tempfile.gettempdir())), staged


def _clear(message):
    """One clear line: a sentence of the extension's own, not an internal error, no traceback."""
    return (bool(message) and "\n" not in message.strip() and "Internal error" not in message
            and "Traceback" not in message and len(message) < 600)


def _record(kind, name, message, written, temp_left, traceback_seen):
    CAMPAIGN.setdefault("log", []).append(f"{kind} | {name[:60]} | {message}")
    CAMPAIGN["tried"] += 1
    ok = _clear(message)
    CAMPAIGN["clear"] += ok
    CAMPAIGN["nothing_written"] += not written
    CAMPAIGN["no_traceback"] += not traceback_seen
    if not ok or written or temp_left or traceback_seen:
        CAMPAIGN["failures"].append((kind, name, message, written, temp_left, traceback_seen))
    CAMPAIGN.setdefault("left_in_temp", 0)
    CAMPAIGN["left_in_temp"] += bool(temp_left)


def _run_batch_case(addon, batch_script, capfd, kind, photo, out, extra=()):
    """Run one photo through the batch as ``run_photos`` does; record the case."""
    before = _temp_state(addon)
    argv = ["blender", "--", "--input", str(photo), "--output", str(out), "--no-preview", "--texture", "1024",
            "--faces", "2000", *extra]
    args = batch_script.parse_args(argv)
    capfd.readouterr()
    code = batch_script.run_photos(addon, args, [str(photo)])
    text = capfd.readouterr()
    lines = [ln for ln in text.out.splitlines() if ln.startswith(("ok ", "FAILED "))]
    message = lines[0].split("): ", 1)[-1] if len(lines) == 1 and lines[0].startswith("FAILED") else \
        (text.out if code == 0 else "")
    written = sorted(os.listdir(out)) if os.path.isdir(out) else []
    after = _temp_state(addon)
    left = sorted(after[0] - before[0]) + sorted(set(after[1]) - set(before[1]))
    _record(kind, os.path.basename(str(photo)), message if code == 1 else f"(exit {code}) {message}", written, left,
            "Traceback" in text.out + text.err)
    for n in written:  # keep the next case's check honest
        shutil.rmtree(os.path.join(out, n), ignore_errors=True)


# ------------------------------------------------------------------------------------------ photos


def _png_chunk(kind, data):
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _bomb_png(side):
    ihdr = struct.pack(">IIBBBBB", side, side, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"IDAT", zlib.compress(b"\0" * 64)) + \
        _png_chunk(b"IEND", b"")


def _bomb_jpeg(side, small_jpeg):
    """A small JPEG whose frame header (SOF0) claims ``side``×``side``."""
    data = bytearray(small_jpeg)
    i = data.index(b"\xff\xc0")
    data[i + 5:i + 9] = struct.pack(">HH", side, side)
    return bytes(data)


def _encoded(fmt, rgb):
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format=fmt)
    return buf.getvalue()


FORMATS = {"PNG": ".png", "JPEG": ".jpg", "WEBP": ".webp", "TIFF": ".tif"}


def photo_cases(folder, rng):
    """(kind, path) of every photo case, written into ``folder``."""
    folder = Path(folder)
    base = (rng.random((160, 120, 3)) * 255).astype(np.uint8)
    cases = []

    def put(kind, name, data):
        p = folder / name
        p.write_bytes(data)
        cases.append((kind, p))

    for fmt, ext in FORMATS.items():
        good = _encoded(fmt, base)
        for k, cut in enumerate(sorted(rng.integers(1, len(good) - 1, size=6))):
            put("truncated", f"truncated_{k}{ext}", good[:cut])
        for k in range(3):
            bad = bytearray(good)
            pos = rng.integers(0, min(24, len(bad)), size=4)
            for i, v in zip(pos, rng.integers(0, 256, size=4)):
                bad[int(i)] = int(v)
            put("corrupt header", f"corrupt_{k}{ext}", bytes(bad))
        put("zero-size", f"empty{ext}", b"")
        put("1x1", f"one_pixel{ext}", _encoded(fmt, base[:1, :1]))
    put("bomb", "bomb.png", _bomb_png(40000))
    put("bomb", "bomb.jpg", _bomb_jpeg(40000, _encoded("JPEG", base)))
    put("wrong extension", "png_inside.jpg", _encoded("PNG", base))
    put("wrong extension", "jpeg_inside.tif", _encoded("JPEG", base))
    put("wrong extension", "text.png", b"this is not a photo\n" * 10)
    put("wrong extension", "motion.webp", b"HIERARCHY\nROOT Hips\n{\n}\n")
    noise = _encoded("PNG", (rng.random((256, 256, 3)) * 255).astype(np.uint8))
    put("non-ASCII name", "фото_人物_é.png", noise)
    put("non-ASCII name", "ＺＥＲＯ　ＷＩＤＴＨ\u200b.png", noise)
    put("long name", "p" * 240 + ".png", noise)
    put("long name", "人" * 80 + ".png", noise)  # 240 bytes in UTF-8
    return cases


def test_campaign_photos(addon, batch_script, capfd, tmp_path):
    rng = np.random.default_rng(SEED)
    src = tmp_path / "photos"
    src.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    for kind, photo in photo_cases(src, rng):
        _run_batch_case(addon, batch_script, capfd, kind, photo, out)
    assert not CAMPAIGN["failures"], CAMPAIGN["failures"]


# ------------------------------------------------------------------------------------------ SMPL


class _EvilReduce:
    def __reduce__(self):
        return (os.system, ("echo campaign-pwned > /dev/null",))


def smpl_cases(folder, smpl_path, addon):
    """Broken SMPL files: wrong keys, wrong shapes, a pickle that runs os.system when unpickled."""
    smpl = ext_module(addon, "rigging.body.smpl")
    data = smpl.read_model_file(smpl_path)
    folder = Path(folder)
    cases = []

    def put(kind, name, obj, raw=None):
        p = folder / name
        p.write_bytes(raw if raw is not None else pickle.dumps(obj, protocol=2))
        cases.append((kind, p))

    put("wrong keys", "no_weights.pkl", {k: v for k, v in data.items() if k != "weights"})
    put("wrong keys", "renamed.pkl", {("x_" + k): v for k, v in data.items()})
    put("wrong shapes", "short_template.pkl", dict(data, v_template=np.asarray(data["v_template"])[:100]))
    put("wrong shapes", "flat_shapedirs.pkl", dict(data, shapedirs=np.zeros(10)))
    put("wrong shapes", "nan_template.pkl", dict(data, v_template=np.full_like(np.asarray(data["v_template"]), np.nan)))
    put("not a dict", "a_list.pkl", [1, 2, 3])
    put("imports os", "evil.pkl", None, raw=pickle.dumps(_EvilReduce(), protocol=2))
    put("imports os", "evil_global.pkl", None, raw=b"cos\nsystem\n(S'echo pwned'\ntR.")
    put("truncated", "truncated.pkl", None, raw=Path(smpl_path).read_bytes()[:5000])
    return cases


def test_campaign_smpl_files(addon, batch_script, job, capfd, tmp_path):
    src = tmp_path / "smpl"
    src.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    before = len(CAMPAIGN["failures"])
    for kind, path in smpl_cases(src, job.smpl, addon):
        _run_batch_case(addon, batch_script, capfd, f"SMPL {kind}", job.photo, out,
                        ["--path", "learned", "--models-dir", job.models_dir, "--smpl", str(path)])
    assert CAMPAIGN["failures"][before:] == []


# ------------------------------------------------------------------------------------------ models


def test_campaign_onnx_with_wrong_inputs(addon, batch_script, job, capfd, tmp_path):
    import learned_standins as S

    out = tmp_path / "out"
    out.mkdir()
    variants = {
        "wrong dtype": ("pifu_geometry_filter.onnx", lambda p: S.filter_model(p, wrong_dtype=True)),
        "wrong size": ("pifu_geometry_filter.onnx", lambda p: S.filter_model(p, wrong_size=True)),
        "wrong channels": ("pifu_colour_filter.onnx",
                           lambda p: S.filter_model(p, "pifu_colour_filter", 256, with_geometry=True)),
        "missing input": ("pifu_colour_filter.onnx", lambda p: S.filter_model(p, "pifu_colour_filter", 512)),
        "another model's file": ("hmr.onnx", lambda p: S.filter_model(p)),
        "not onnx": ("pifu_geometry_query.onnx", lambda p: Path(p).write_bytes(b"\x08\x07garbage")),
    }
    before = len(CAMPAIGN["failures"])
    for kind, (name, make) in variants.items():
        models = tmp_path / kind.replace(" ", "_")
        shutil.copytree(job.models_dir, models)
        make(str(models / name))
        _run_batch_case(addon, batch_script, capfd, f"ONNX {kind}", job.photo, out,
                        ["--path", "learned", "--models-dir", str(models), "--smpl", job.smpl])
    assert CAMPAIGN["failures"][before:] == []


# ------------------------------------------------------------------------------------------ BVH


@pytest.fixture(scope="module")
def character(addon, job):
    bpy.ops.wm.read_homefile(use_empty=True)
    prefs = bpy.context.preferences.addons[addon.__name__].preferences
    saved = prefs.models_dir, prefs.smpl_file
    prefs.models_dir, prefs.smpl_file = job.models_dir, job.smpl
    try:
        assert bpy.ops.charphoto.add_character(filepath=job.photo, path="learned", texture_size="1024",
                                               target_faces=2000) == {"FINISHED"}
    finally:
        prefs.models_dir, prefs.smpl_file = saved
    return bpy.context.view_layer.objects.active


def _valid_bvh_text():
    import bvh_writer

    buf = Path(tempfile.mkdtemp(prefix="campaign-bvh-")) / "v.bvh"
    bvh_writer.write_bvh(str(buf), bvh_writer.make_clip("mixamo", n_frames=4, fps=30.0))
    text = buf.read_text()
    shutil.rmtree(buf.parent)
    return text


def _run_mocap_case(addon, arm, kind, path):
    before = _temp_state(addon)
    tracks = {t.name for t in arm.animation_data.nla_tracks}
    actions = set(bpy.data.actions[:])
    message, tb = "", False
    try:
        bpy.ops.charphoto.apply_mocap(filepath=str(path))
        message = "applied"
    except RuntimeError as err:
        message = str(err).replace("Error: ", "", 1).strip()
        tb = "Traceback" in message
    except Exception as err:  # noqa: BLE001 — counted as a failure of the campaign
        message, tb = f"{type(err).__name__}: {err}", True
    # what a failed (or a strange but valid) file added is removed, so every case starts alike
    for t in [t for t in arm.animation_data.nla_tracks if t.name not in tracks]:
        arm.animation_data.nla_tracks.remove(t)
    for a in [a for a in bpy.data.actions if a not in actions]:
        bpy.data.actions.remove(a)
    after = _temp_state(addon)
    left = sorted(after[0] - before[0]) + sorted(set(after[1]) - set(before[1]))
    _record(kind, Path(path).name, message, [], left, tb)


def bvh_cases(folder, valid):
    folder = Path(folder)
    cases = []

    def put(kind, name, text):
        p = folder / name
        p.write_text(text, encoding="utf-8", errors="surrogateescape")
        cases.append((kind, p))

    head, motion = valid.split("MOTION", 1)
    lines = motion.strip().splitlines()
    put("missing MOTION", "no_motion.bvh", head)
    put("NaN values", "nan.bvh", head + "MOTION\n" + "\n".join(lines[:2]) + "\n" +
        "\n".join(" ".join("nan" for _ in ln.split()) for ln in lines[2:]) + "\n")
    put("huge values", "huge.bvh", head + "MOTION\n" + "\n".join(lines[:2]) + "\n" +
        "\n".join(" ".join("1e300" for _ in ln.split()) for ln in lines[2:]) + "\n")
    put("huge values", "huge_offsets.bvh", valid.replace("OFFSET 0", "OFFSET 1e308", 3))
    put("empty", "empty.bvh", "")
    deep = ["HIERARCHY", "ROOT j0", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition Zrotation "
            "Xrotation Yrotation"]
    for i in range(1, 10000):
        deep += [f"JOINT j{i}", "{", "OFFSET 0 0.01 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    deep += ["End Site", "{", "OFFSET 0 0.01 0", "}"] + ["}"] * 10000
    channels = 6 + 3 * 9999
    put("10,000 joints (deep)", "deep.bvh", "\n".join(deep) + "\nMOTION\nFrames: 1\nFrame Time: 0.0333\n" +
        " ".join(["0"] * channels) + "\n")
    wide = ["HIERARCHY", "ROOT Hips", "{", "OFFSET 0 0 0", "CHANNELS 6 Xposition Yposition Zposition Zrotation "
            "Xrotation Yrotation"]
    for i in range(1, 10000):
        wide += [f"JOINT j{i}", "{", f"OFFSET {i * 1e-4} 0.1 0", "CHANNELS 3 Zrotation Xrotation Yrotation",
                 "End Site", "{", "OFFSET 0 0.01 0", "}", "}"]
    wide += ["}"]
    put("10,000 joints (wide)", "wide.bvh", "\n".join(wide) + "\nMOTION\nFrames: 1\nFrame Time: 0.0333\n" +
        " ".join(["0"] * channels) + "\n")
    return cases


def test_campaign_bvh_files(addon, character, tmp_path):
    before = len(CAMPAIGN["failures"])
    for kind, path in bvh_cases(tmp_path, _valid_bvh_text()):
        _run_mocap_case(addon, character, f"BVH {kind}", path)
    assert CAMPAIGN["failures"][before:] == []


MUTATIONS = st.lists(st.tuples(st.sampled_from(["delete", "duplicate", "swap", "token", "truncate", "insert"]),
                               st.floats(0, 1, allow_nan=False), st.sampled_from(
                                   ["nan", "inf", "-1e309", "1e308", "{", "}", "JOINT", "ROOT x", "CHANNELS 7",
                                    "CHANNELS -3", "Frames: 0", "Frames: 1e9", "Frame Time: -1", "End Site", "",
                                    "\x00", "é", "MOTION", "OFFSET", "3.5.6"])), min_size=1, max_size=4)


def _mutate(text, mutations):
    lines = text.splitlines()
    for m, (kind, where, payload) in enumerate(mutations):
        if not lines:
            break
        # spread over the file (hypothesis favours 0.0, which would always hit the first line)
        i = min(int(((where + 0.618034 * (m + 1)) % 1.0) * len(lines)), len(lines) - 1)
        if kind == "delete":
            del lines[i]
        elif kind == "duplicate":
            lines.insert(i, lines[i])
        elif kind == "swap":
            j = (i + 7) % len(lines)
            lines[i], lines[j] = lines[j], lines[i]
        elif kind == "token":
            toks = lines[i].split() or [""]
            toks[min(int(where * 97) % len(toks), len(toks) - 1)] = payload
            lines[i] = " ".join(toks)
        elif kind == "truncate":
            lines = lines[:i]
        else:
            lines.insert(i, payload)
    return "\n".join(lines) + "\n"


def test_campaign_bvh_generated(addon, character, tmp_path):
    valid = _valid_bvh_text()
    before = len(CAMPAIGN["failures"])
    counter = {"n": 0}

    @seed(SEED)
    @settings(max_examples=100, derandomize=True, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(MUTATIONS)
    def case(mutations):
        counter["n"] += 1
        p = tmp_path / f"generated_{counter['n']:03d}.bvh"
        p.write_text(_mutate(valid, mutations), encoding="utf-8")
        _run_mocap_case(addon, character, "BVH generated", p)

    case()
    assert CAMPAIGN["failures"][before:] == []


def test_campaign_counts():
    c = CAMPAIGN
    print(f"\nbad-input campaign (seed {SEED}): {c['tried']} cases tried, {c['clear']} with one clear message, "
          f"{c['nothing_written']} wrote nothing to the output, {c['tried'] - c.get('left_in_temp', 0)} left "
          f"nothing in temporary folders, {c['no_traceback']} without a traceback")
    for line in c.get("log", []):
        print("  " + line)
    assert c["tried"] >= 150 and not c["failures"], c["failures"]
