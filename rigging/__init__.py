"""bpy-free rigging core: body models, skinning, weight transfer, un-posing, the Character record."""
