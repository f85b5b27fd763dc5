"""The photo stage: reading the photo, finding the person, the landmark and face models."""
