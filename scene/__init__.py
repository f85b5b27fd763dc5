"""The Blender-building layer (bpy): turns a core ``Character`` into Blender data, mocap, exports."""
