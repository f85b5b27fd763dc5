"""The extension registers the way Blender registers extensions, and leaves nothing behind."""

import importlib

import bpy
import pytest


def _add_menu_draw_names():
    return [f.__name__ for f in bpy.types.VIEW3D_MT_add._dyn_ui_initialize()]


def test_registered_as_an_extension(addon):
    assert addon.__name__ == "bl_ext.charphoto_dev.character_from_photo"
    assert addon.__name__ in bpy.context.preferences.addons
    for cls in addon.classes:
        assert cls.is_registered, cls.__name__
    assert bpy.ops.charphoto.add_character.idname() == "CHARPHOTO_OT_add_character"
    assert "draw_add_menu" in _add_menu_draw_names()
    prefs = bpy.context.preferences.addons[addon.__name__].preferences
    assert type(prefs).bl_idname == addon.__name__
    for prop in ("models_dir", "smpl_file", "threads"):
        assert hasattr(prefs, prop)


def test_every_operator_is_under_the_prefix(addon):
    ops = [c for c in addon.classes if issubclass(c, bpy.types.Operator)]
    assert ops
    assert all(c.bl_idname.startswith("charphoto.") for c in ops)


def test_unregister_leaves_no_class_or_menu_entry(addon):
    classes = list(addon.classes)
    assert bpy.ops.preferences.addon_disable(module=addon.__name__) == {"FINISHED"}
    try:
        for cls in classes:
            assert not cls.is_registered, f"{cls.__name__} still registered"
            assert not hasattr(bpy.types, cls.__name__)
        assert "draw_add_menu" not in _add_menu_draw_names()
        assert "add_character" not in dir(bpy.ops.charphoto)
    finally:
        assert bpy.ops.preferences.addon_enable(module=addon.__name__) == {"FINISHED"}
    assert "draw_add_menu" in _add_menu_draw_names()


def test_add_operator_rejects_bad_files_and_leaves_the_scene(clean_scene, tmp_path):
    before = (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.collections))
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    with pytest.raises(RuntimeError, match="broken.png"):
        bpy.ops.charphoto.add_character(filepath=str(broken))
    with pytest.raises(RuntimeError, match="not a supported photo type"):
        bpy.ops.charphoto.add_character(filepath=str(tmp_path / "person.gif"))
    with pytest.raises(RuntimeError, match="not found"):
        bpy.ops.charphoto.add_character(filepath=str(tmp_path / "missing.jpg"))
    assert (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.collections)) == before


def test_preferences_status_names_a_damaged_model(addon, tmp_path):
    prefs_mod = importlib.import_module(addon.__name__ + ".ui.preferences")
    registry = importlib.import_module(addon.__name__ + ".inference.learned.registry")
    spec = registry.LEARNED_MODELS[0]
    (tmp_path / spec.filename).write_bytes(b"not an onnx file")
    prefs = prefs_mod.get_preferences()
    prefs.models_dir = str(tmp_path)
    try:
        rows = {label: (found, ok, msg) for label, found, ok, msg in prefs_mod.model_status_rows(prefs)}
    finally:
        prefs.models_dir = ""
    found, ok, msg = rows[spec.label]
    assert found and not ok and spec.filename in msg
    others = [r for label, r in rows.items() if label != spec.label and label != "SMPL body model"]
    assert others and all(not found for found, _, _ in others)
    assert rows["SMPL body model"][0] is False
