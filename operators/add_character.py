"""Add → Character from Photo: pick a photo, validate it, build the character."""

import bpy
from bpy.props import StringProperty
from bpy.types import Operator
from bpy_extras.io_utils import ImportHelper

from ..errors import CharPhotoError

PHOTO_GLOB = "*.png;*.jpg;*.jpeg;*.webp;*.tif;*.tiff"


class CHARPHOTO_OT_add_character(Operator, ImportHelper):
    """Build a rigged, textured character from one full-body photo of a person"""

    bl_idname = "charphoto.add_character"
    bl_label = "Character from Photo"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default=PHOTO_GLOB, options={"HIDDEN"})

    def execute(self, context):
        from ..inference.photo import load_photo

        try:
            photo = load_photo(bpy.path.abspath(self.filepath))
        except CharPhotoError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        self.report(
            {"WARNING"},
            f"Photo '{bpy.path.basename(photo.path)}' ({photo.width}×{photo.height}) is valid; "
            "the reconstruction pipeline is not installed in this build yet.",
        )
        return {"CANCELLED"}


classes = (CHARPHOTO_OT_add_character,)
