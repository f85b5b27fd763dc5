"""General geometry and image maths shared by every stage (numpy/scipy, bpy-free)."""
