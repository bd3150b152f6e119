"""vlmplan's exceptions: one tree under :class:`VlmplanError`, all declared here.

The Rust core raises the planning ones too (the binding imports this module once and raises its
classes), so Python and Rust errors are the same classes. Every message says what to fix; the CLI
prints it as one line (``vlmplan: error: ...``) and exits with status 2.

::

    VlmplanError
    ├── SceneError                a scene declaration or scene file (names the field)
    ├── RobotModelError           a robot description (URDF, collision mesh)
    ├── InvalidProblemError       a problem that cannot be planned (dimension, NaN, bounds)
    │   └── CollisionError        a start or goal in collision (names the object)
    ├── SettingsError             planner/scorer/method settings, names, sizes, options
    │   ├── RenderError           image sizes, layouts, cameras, colours
    │   └── ClusterError          a Ray cluster that cannot be reached or used
    ├── InstructionError          an instruction that names no known preference or object
    ├── DatasetError              a dataset directory: missing manifest, torn records, quotas
    │   ├── DatasetConfigError    a dataset config (names the field)
    │   ├── AnnotationError       a human-annotations file (names the file, line and field)
    │   └── StorageError          an output location: unknown URL protocol, unwritable, exists
    ├── RecordsError              an eval-records file: unreadable, not records, another run's
    ├── ViewerError               bad viewer input (a form, a runs file)
    └── VLMError                  a VLM request that failed (after its retries)
        ├── VLMQueryError         a query that cannot be sent (image format, empty colours)
        ├── VLMConnectionError    the server could not be reached or cut the connection
        ├── VLMHTTPError          an HTTP error status (``status``)
        ├── VLMTimeout            no complete answer within the timeout
        └── VLMBadResponse        a 2xx body that is not a chat completion

Every :class:`VLMError` has a ``kind`` (``"error"``, ``"query"``, ``"connection"``, ``"http"``,
``"timeout"``, ``"bad_response"``: what an eval record's ``error.kind`` says), a ``status`` (the
HTTP status, None for the others) and ``attempts``.

Classes that stand for bad input also derive from :class:`ValueError` (and :class:`VLMTimeout`
from :class:`TimeoutError`), so ``except ValueError`` keeps working for callers that use it.
"""

from __future__ import annotations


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
    """Settings, names or options that cannot be used: planner settings, planner and cost names,
    scorers, query methods, command-line options that do not go together."""


class RenderError(SettingsError):
    """An image that cannot be rendered as asked: size, layout, camera, colours, frames."""


class ClusterError(SettingsError):
    """A Ray cluster that cannot be used: Ray missing, an address that cannot be reached, a
    cluster that refuses the connection."""


class InstructionError(VlmplanError, ValueError):
    """An instruction that names no preference the vocabulary knows, or an unknown object."""


class DatasetError(VlmplanError):
    """A dataset directory that cannot be used: no manifest, a torn or missing record, quotas that
    cannot be met, a directory built from another config."""


class DatasetConfigError(DatasetError, ValueError):
    """A dataset config that cannot be used (the message names the field)."""


class AnnotationError(DatasetError, ValueError):
    """A human-annotations file that cannot be read (the message names the file, line and field),
    or an annotation that does not fit the dataset (an unknown problem, a colour not shown)."""


class StorageError(DatasetError, ValueError):
    """An output location that cannot be used: an unknown fsspec protocol or its package missing,
    a location that cannot be written, an export destination that already exists."""


class RecordsError(VlmplanError):
    """An eval-records file that cannot be used: unreadable, not eval records, or written by a
    run with another configuration than the one resuming it."""


class ViewerError(VlmplanError):
    """Bad viewer input: a dataset directory without a manifest, a bad runs file, a bad form."""


class VLMError(VlmplanError):
    """A VLM request that failed (after its retries, for retryable failures)."""

    #: What failed, as eval records name it.
    kind: str = "error"
    #: The HTTP status (None when no status was received).
    status: int | None = None
    #: Attempts made before giving up (0 when the query never went out).
    attempts: int = 0


class VLMQueryError(VLMError, ValueError):
    """A query that cannot be sent (an image that is neither PNG nor JPEG, an empty colour list)."""

    kind = "query"


class VLMConnectionError(VLMError):
    """The server could not be reached, or closed the connection before a whole answer."""

    kind = "connection"


class VLMHTTPError(VLMError):
    """The server answered with an HTTP error status (:attr:`status`)."""

    kind = "http"

    def __init__(self, message: str, status: int) -> None:
        super().__init__(message)
        self.status = status


class VLMTimeout(VLMError, TimeoutError):
    """An attempt took longer than the per-request timeout (or the connection timed out)."""

    kind = "timeout"


class VLMBadResponse(VLMError, ValueError):
    """A 2xx response whose body is not a chat completion: malformed or truncated JSON, no
    choices, no message content."""

    kind = "bad_response"


__all__ = [
    "VlmplanError",
    "SceneError",
    "RobotModelError",
    "InvalidProblemError",
    "CollisionError",
    "SettingsError",
    "RenderError",
    "InstructionError",
    "DatasetError",
    "DatasetConfigError",
    "AnnotationError",
    "StorageError",
    "ClusterError",
    "RecordsError",
    "ViewerError",
    "VLMError",
    "VLMQueryError",
    "VLMConnectionError",
    "VLMHTTPError",
    "VLMTimeout",
    "VLMBadResponse",
]
