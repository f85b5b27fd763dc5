"""Photo texturing: visibility, light damping, the face, the back fill and the texel fill."""
