"""bpy-free inference core: photo loading, person detection, learned and built-in reconstruction."""
