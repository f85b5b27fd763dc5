"""Render an animated preview of the selected character: a rest-pose turntable, then each NLA clip.

In the UI the operator is modal: one frame is rendered per timer event, with a progress bar and status
text, and ESC cancels (the character is restored and the temporary scene removed). Headless
(``bpy.app.background``) it runs synchronously. The heavy module is imported lazily.
"""

import os

import bpy
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy.types import Operator
from bpy_extras.io_utils import ExportHelper

from ..errors import CharPhotoError
from .character_tools import find_character

_EXT = {"MP4": ".mp4", "WEBP": ".webp", "GIF": ".gif"}


class CHARPHOTO_OT_preview_video(Operator, ExportHelper):
    """Render a preview video of the selected character: a turntable in rest pose, then each applied clip"""

    bl_idname = "charphoto.preview_video"
    bl_label = "Render Preview Video"
    bl_options = {"REGISTER"}

    filename_ext = ".mp4"
    filter_glob: StringProperty(default="*.mp4;*.webp;*.gif", options={"HIDDEN"})
    video_format: EnumProperty(
        name="Format",
        items=[("AUTO", "Automatic", "MP4 where this Blender has FFmpeg, otherwise animated WebP"),
               ("MP4", "MP4 (H.264)", "Through Blender's FFmpeg"),
               ("WEBP", "Animated WebP", "Written with Pillow"),
               ("GIF", "Animated GIF", "Written with Pillow")],
        default="AUTO")
    resolution: IntProperty(name="Resolution", description="Width and height of the video in pixels",
                            default=480, min=64, max=2048)
    engine: EnumProperty(
        name="Engine",
        items=[("WORKBENCH", "Workbench", "Fast (well under a second per frame)"),
               ("CYCLES", "Cycles", "Low samples, soft shadow on a shadow catcher (seconds per frame)"),
               ("EEVEE", "EEVEE", "Slow without a GPU")],
        default="WORKBENCH")
    seconds_per_clip: FloatProperty(name="Seconds per Clip", description="Length of each clip in the video "
                                    "(0: the whole clip; a longer time loops it)", default=0.0, min=0.0, max=120.0)
    turntable_seconds: FloatProperty(name="Turntable Seconds", description="One turn around the rest pose "
                                     "(0: no turntable)", default=2.0, min=0.0, max=60.0)
    fps: IntProperty(name="Frame Rate", default=24, min=1, max=60)

    _timer = None
    _steps = None

    @classmethod
    def poll(cls, context):
        arm, mesh = find_character(context)
        if arm is None or mesh is None:
            cls.poll_message_set("Select a character made by Character from Photo")
            return False
        return True

    def _container(self):
        if self.video_format != "AUTO":
            return self.video_format
        from ..scene.preview_video import default_container

        return default_container()

    def check(self, context):
        ext = _EXT[self._container()]
        if self.filename_ext != ext:
            self.filename_ext = ext
        return super().check(context)

    def invoke(self, context, event):
        self.filename_ext = _EXT[self._container()]
        if not self.filepath:
            arm, _ = find_character(context)
            folder = os.path.dirname(bpy.data.filepath) if bpy.data.filepath else os.path.expanduser("~")
            self.filepath = os.path.join(folder, f"{bpy.path.clean_name(arm.name)}_preview{self.filename_ext}")
        return super().invoke(context, event)

    def _make_steps(self, context):
        from ..scene.assemble import CharacterObjects
        from ..scene.preview_video import preview_video_steps

        arm, mesh = find_character(context)
        coll = arm.users_collection[0] if arm.users_collection else None
        path = bpy.path.abspath(self.filepath)
        return preview_video_steps(
            CharacterObjects(coll, arm, mesh), os.path.splitext(path)[0], resolution=self.resolution,
            seconds_per_clip=self.seconds_per_clip or None, turntable_seconds=self.turntable_seconds,
            fps=self.fps, engine=self.engine, container=self.video_format)

    def _finish(self, result):
        self.report({"INFO"}, f"Preview video written: {result['file']} ({result['frames']} frames, "
                              f"{result['seconds_per_frame']:.2f} s per frame; frames in {result['frames_dir']})")
        return {"FINISHED"}

    def execute(self, context):
        if not self.filepath:
            self.report({"ERROR"}, "Choose where to save the preview video.")
            return {"CANCELLED"}
        steps = self._make_steps(context)
        if not bpy.app.background and context.window is not None:
            return self._start_modal(context, steps)
        try:
            while True:
                next(steps)
        except StopIteration as done:
            return self._finish(done.value)
        except (CharPhotoError, OSError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        finally:
            steps.close()

    # -- modal (UI) ---------------------------------------------------------------------------------
    def _start_modal(self, context, steps):
        self._steps = steps
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.progress_begin(0, 100)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _end_modal(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        context.workspace.status_text_set(None)
        if self._steps is not None:
            self._steps.close()       # restores the character and removes the temporary scene
            self._steps = None

    def modal(self, context, event):
        if event.type == "ESC" and event.value == "PRESS":
            self._end_modal(context)
            self.report({"WARNING"}, "Preview video cancelled")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}
        try:
            fraction, stage = next(self._steps)
        except StopIteration as done:
            self._steps = None
            self._end_modal(context)
            return self._finish(done.value)
        except Exception as err:  # noqa: BLE001 — a modal handler must not die with the temporary scene left
            self._steps = None
            self._end_modal(context)
            msg = str(err) if isinstance(err, (CharPhotoError, OSError)) else f"Preview video failed: {err}"
            self.report({"ERROR"}, msg)
            return {"CANCELLED"}
        context.window_manager.progress_update(int(fraction * 100))
        context.workspace.status_text_set(f"Character from Photo: {stage} ({fraction * 100:.0f}%) — ESC to cancel")
        return {"RUNNING_MODAL"}


classes = (CHARPHOTO_OT_preview_video,)
