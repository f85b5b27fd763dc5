"""The built-in reconstruction: Anny fitted to BlazePose, the clothed surface, garments."""
