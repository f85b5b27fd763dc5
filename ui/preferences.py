"""Add-on preferences: where the learned models and the SMPL file live, inference threads, model status."""

import os

import bpy
from bpy.props import IntProperty, StringProperty
from bpy.types import AddonPreferences

from ..addon_package import PACKAGE


class CHARPHOTO_AP_preferences(AddonPreferences):
    bl_idname = PACKAGE

    models_dir: StringProperty(
        name="Learned models folder",
        description="Folder holding the PIFu and HMR ONNX files exported with the tools/ commands",
        subtype="DIR_PATH",
    )
    smpl_file: StringProperty(
        name="SMPL model file",
        description="Your own SMPL_NEUTRAL.pkl (or the .npz converted from it); never shipped with the extension",
        subtype="FILE_PATH",
    )
    threads: IntProperty(
        name="Inference threads",
        description="CPU threads for onnxruntime (0 uses every core)",
        default=0, min=0, max=256,
    )

    def draw(self, context):
        layout = self.layout
        layout.prop(self, "models_dir")
        layout.prop(self, "smpl_file")
        layout.prop(self, "threads")
        box = layout.box()
        box.label(text="Models")
        for row in model_status_rows(self):
            line = box.row()
            line.label(text=row[0], icon="CHECKMARK" if row[2] else ("ERROR" if row[1] else "X"))
            line.label(text=row[3])


def model_status_rows(prefs):
    """(label, found, ok, message) for each model the extension knows."""
    from ..inference.model_registry import check_models

    rows = [(s.spec.label, s.found, s.ok, s.message) for s in check_models(bpy.path.abspath(prefs.models_dir))]
    smpl = bpy.path.abspath(prefs.smpl_file)
    if not prefs.smpl_file:
        rows.append(("SMPL body model", False, False, "not set (needed by the learned path only)"))
    elif not os.path.isfile(smpl):
        rows.append(("SMPL body model", False, False, f"not found: {smpl}"))
    else:
        rows.append(("SMPL body model", True, True, os.path.basename(smpl)))
    return rows


def get_preferences(context=None):
    """Typed accessor for this extension's preferences."""
    context = context or bpy.context
    return context.preferences.addons[PACKAGE].preferences


classes = (CHARPHOTO_AP_preferences,)
