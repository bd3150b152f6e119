"""vlmplan's exceptions: one tree under :class:`VlmplanError`.

The Rust core raises these too (the binding imports this module when it raises), so Python and
Rust errors are the same classes.
"""


class VlmplanError(Exception):
    """Base class of every vlmplan error."""


class SceneError(VlmplanError, ValueError):
    """A scene declaration or scene file that cannot be used (the message names the field)."""


class RobotModelError(VlmplanError, ValueError):
    """A robot description (URDF, collision mesh) that cannot be read or used."""


class InvalidProblemError(VlmplanError, ValueError):
    """A planning problem that cannot be planned: wrong dimension, NaN, out of bounds."""


class CollisionError(InvalidProblemError):
    """A start or goal configuration is in collision (the message names the object)."""


class SettingsError(VlmplanError, ValueError):
    """Planner settings, planner names or cost names that cannot be used."""
