"""Body models (Anny, SMPL), their safe loading, skinning and body parts."""
