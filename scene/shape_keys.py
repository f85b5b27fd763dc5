"""The character's shape keys (``Character.shape_keys``: the face's blinks, ``jawOpen`` and the visemes) on its
Blender mesh: a ``Basis`` key and one relative key per shape, at value 0. The glTF exporter writes them as
morph targets (with their names in the mesh's ``extras.targetNames``), the FBX exporter as blend shapes."""

import numpy as np

from .axes import to_blender

BASIS = "Basis"


def add_shape_keys(mesh_obj, character):
    """Add the character's shape keys to ``mesh_obj`` (whose vertices are ``character.rest_verts``); returns
    the names added."""
    keys = character.shape_keys or {}
    if not keys:
        return []
    rest = np.asarray(character.rest_verts, dtype=np.float64)
    mesh_obj.shape_key_add(name=BASIS, from_mix=False)
    for name, delta in keys.items():
        kb = mesh_obj.shape_key_add(name=name, from_mix=False)
        kb.data.foreach_set("co", to_blender(rest + np.asarray(delta, np.float64)).astype(np.float32).ravel())
        kb.value = 0.0
        kb.slider_max = 1.0
    mesh_obj.data.shape_keys.use_relative = True
    return list(keys)
