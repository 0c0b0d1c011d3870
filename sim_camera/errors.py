"""Exceptions of the simulated camera."""


class SceneError(ValueError):
    """Invalid scene, camera or sensor configuration for rendering."""
