"""Add → Character from Photo: pick a photo, reconstruct the character off the main thread, build it.

The bpy-free pipeline runs as a ``ThreadJob`` (``operators/base.py``: progress bar, status text, ESC to cancel;
synchronous when ``bpy.app.background``); only the main thread touches bpy, once the worker is done, through
``scene/assemble.py``. Failures leave the scene as it was.

No redo panel (``bl_options`` has UNDO but not REGISTER): a redo re-runs ``execute``, which here means the
whole reconstruction again, tens of seconds per tweak. Run synchronously that would freeze Blender on every
click in the panel; run as a job it would start a second job over the first result. The options are set in
the file browser's side panel before the one job starts, and one Undo removes the character.
"""

import os

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..errors import InputError
from .base import JobOperator
from .job_runner import ThreadJob

PHOTO_GLOB = "*.png;*.jpg;*.jpeg;*.webp;*.tif;*.tiff"


def pipeline_options(op, context):
    from ..pipeline import Options
    from ..ui.preferences import get_preferences

    prefs = get_preferences(context)
    return Options(texture_size=int(op.texture_size), target_faces=op.target_faces, rest_pose=op.rest_pose,
                   path=op.path, models_dir=bpy.path.abspath(prefs.models_dir),
                   smpl_file=bpy.path.abspath(prefs.smpl_file), threads=prefs.threads)


def mocap_paths(text):
    return [bpy.path.abspath(p.strip()) for p in text.split(";") if p.strip()]


class CHARPHOTO_OT_add_character(JobOperator, ImportHelper):
    """Build a rigged, textured character from one full-body photo of a person"""

    bl_idname = "charphoto.add_character"
    bl_label = "Character from Photo"
    bl_options = {"UNDO"}  # no REGISTER: no redo panel, see the module's docstring

    filter_glob: StringProperty(default=PHOTO_GLOB, options={"HIDDEN"})
    texture_size: EnumProperty(name="Texture", items=[("1024", "1024 px", ""), ("2048", "2048 px", ""),
                                                      ("4096", "4096 px", "")], default="2048",
                               description="Size of the baked texture")
    target_faces: IntProperty(name="Mesh density", default=40000, min=2000, max=500000,
                              description="Faces of the character's mesh")
    rest_pose: EnumProperty(name="Rest pose", items=[("A", "A-pose", "Arms about 45° down"),
                                                     ("T", "T-pose", "Arms horizontal")], default="A")
    path: EnumProperty(name="Method", items=[
        ("auto", "Automatic", "Learned models when installed and valid, else built-in"),
        ("builtin", "Built-in", "BlazePose + the Anny body model, shipped with the extension"),
        ("learned", "Learned", "PIFu + HMR models from the preferences' models folder")], default="auto")
    apply_photo_pose: BoolProperty(name="Apply photo pose", default=False,
                                   description="Leave the character standing as in the photo")
    rigify_controls: BoolProperty(name="Rigify Controls", default=False,
                                  description="Bind Blender's Rigify controls (IK/FK limbs, torso, fingers) on top "
                                              "of the deform skeleton; mocap keeps playing through them")
    mocap_files: StringProperty(name="Mocap (BVH)", default="",
                                description="BVH files to apply as NLA strips, separated by ';'")

    def draw(self, context):
        layout = self.layout
        for prop in ("texture_size", "target_faces", "rest_pose", "path", "apply_photo_pose", "rigify_controls",
                     "mocap_files"):
            layout.prop(self, prop)

    def run(self, context):
        from .. import pipeline
        from ..inference.photo.load import check_photo_path

        photo = bpy.path.abspath(self.filepath)
        check_photo_path(photo)
        missing = [p for p in mocap_paths(self.mocap_files) if not os.path.isfile(p)]
        if missing:
            raise InputError(f"Mocap file not found: {missing[0]}")
        options = pipeline_options(self, context).check()
        job = ThreadJob(lambda progress, cancelled: pipeline.run(photo, options, progress=progress, cancel=cancelled),
                        name="charphoto-pipeline")
        return self.start_job(context, job)

    def finish_job(self, context, result):
        from ..scene.assemble import add_character_to_scene

        objs, warnings = add_character_to_scene(
            result.character, context, photo_path=bpy.path.abspath(self.filepath),
            location=context.scene.cursor.location.copy(), photo_pose=self.apply_photo_pose,
            mocap=mocap_paths(self.mocap_files), rig="rigify" if self.rigify_controls else "plain")
        for w in list(result.report.get("warnings", [])) + warnings:
            self.report({"WARNING"}, w)
        verdict = (result.report.get("quality") or {}).get("verdict", "not checked")
        level = {"WARNING"} if verdict == "poor" else {"INFO"}
        self.report(level, f"Character '{result.character.name}' built in "
                           f"{result.report.get('total_seconds', 0):.1f} s; quality: {verdict}")
        return {"FINISHED"}


classes = (CHARPHOTO_OT_add_character,)
