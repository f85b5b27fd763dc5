"""Motion: BVH reading, bone roles and retargeting onto the character's skeleton."""
