"""Exceptions of the vision package."""


class VisionError(ValueError):
    """Invalid camera description, marker definition, image or detector setting."""
