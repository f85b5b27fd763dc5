"""The self-check: the finished character measured against the photo, and its verdict."""
