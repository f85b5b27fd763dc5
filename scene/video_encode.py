"""Encoding the preview video's PNG frames: H.264 MP4 through Blender's own FFmpeg (a temporary sequencer scene),
or an animated WebP/GIF with Pillow where the build has no FFmpeg."""

import os
import shutil
import tempfile

import bpy

from ..errors import InputError


def encode_mp4(frame_paths, out_path, fps, resolution, added):
    """Encode the PNG frames to H.264 MP4 with Blender's FFmpeg through a temporary sequencer scene."""
    enc = bpy.data.scenes.new("CharPhoto Preview Encode")
    added.append((bpy.data.scenes, enc))
    r = enc.render
    r.resolution_x = r.resolution_y = int(resolution)
    r.resolution_percentage = 100
    r.fps, r.fps_base = int(fps), 1.0
    r.use_sequencer = True
    r.use_compositing = False
    enc.view_settings.view_transform = "Standard"
    enc.view_settings.look = "None"
    enc.display_settings.display_device = "sRGB"
    ed = enc.sequence_editor_create()
    strips = getattr(ed, "strips", None)
    if strips is None:
        strips = ed.sequences
    strip = strips.new_image("frames", frame_paths[0], 1, 1)
    for p in frame_paths[1:]:
        strip.elements.append(os.path.basename(p))
    enc.frame_start, enc.frame_end = 1, len(frame_paths)
    im = r.image_settings
    if hasattr(im, "media_type"):
        im.media_type = "VIDEO"
    im.file_format = "FFMPEG"
    ff = r.ffmpeg
    ff.format = "MPEG4"
    ff.codec = "H264"
    ff.constant_rate_factor = "HIGH"
    ff.ffmpeg_preset = "GOOD"
    ff.audio_codec = "NONE"
    # the encoder's own output name is Blender's: encode in the system's temporary folder, then move
    tmpdir = tempfile.mkdtemp(prefix="charphoto-video-")
    try:
        r.filepath = os.path.join(tmpdir, "preview")
        bpy.ops.render.render(animation=True, scene=enc.name)
        made = [f for f in os.listdir(tmpdir) if f.lower().endswith(".mp4")]
        if len(made) != 1:
            raise InputError(f"Blender's FFmpeg wrote no video (found {made}).")
        shutil.move(os.path.join(tmpdir, made[0]), out_path)
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def encode_pillow(frame_paths, out_path, fps, container):
    from PIL import Image

    frames = []
    for p in frame_paths:
        with Image.open(p) as im:
            frames.append(im.convert("RGB"))
    duration = int(round(1000.0 / fps))
    if container == "WEBP":
        frames[0].save(out_path, save_all=True, append_images=frames[1:], duration=duration, loop=0,
                       quality=85, method=1)
    else:
        pal = [f.quantize(colors=255, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE) for f in frames]
        pal[0].save(out_path, save_all=True, append_images=pal[1:], duration=duration, loop=0, disposal=1,
                    optimize=False)


def default_container():
    if bpy.app.build_options.codec_ffmpeg:
        return "MP4"
    from PIL import features

    return "WEBP" if features.check("webp_anim") else "GIF"
