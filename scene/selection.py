"""Which character the user has selected: the one query the sidebar and the operators share (bpy only, so the
extension's enable stays light: the scene builders load when an operator runs)."""

CHARACTER_PROP = "charphoto_joint_names"  # set by scene/build.py on every character armature
DEFORM_RIG_PROP = "charphoto_deform_rig"  # set by scene/rigify.py on a control rig: its deform armature's name


def find_character(context):
    """(armature, mesh) of the character the active object belongs to, or (None, None)."""
    ob = context.active_object
    if ob is None:
        return None, None
    arm = ob if ob.type == "ARMATURE" else ob.parent if ob.parent and ob.parent.type == "ARMATURE" else None
    if arm is not None and DEFORM_RIG_PROP in arm:  # a Rigify control rig: its character's deform armature
        arm = context.scene.objects.get(arm[DEFORM_RIG_PROP])
    if arm is None or CHARACTER_PROP not in arm:
        return None, None
    mesh = next((c for c in arm.children if c.type == "MESH"), None)
    return arm, mesh


def character_objects(context):
    """``scene.assemble.CharacterObjects`` of the selected character (the operators' poll made sure of one)."""
    from .assemble import CharacterObjects

    arm, mesh = find_character(context)
    return CharacterObjects(arm.users_collection[0] if arm.users_collection else None, arm, mesh)
