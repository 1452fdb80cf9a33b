"""Exception hierarchy of apfsa-mj.

Every error a user can cause (a bad scene file, a bad setting, an unknown name) is an
:class:`ApfsaError`. The command-line interface prints its message as one line and exits
with status 2; the Python API raises it so callers can catch one base class.
"""

from __future__ import annotations


class ApfsaError(Exception):
    """Base class of every error apfsa-mj raises on purpose."""


class SceneError(ApfsaError, ValueError):
    """A scene file or scene description breaks the interchange format.

    Attributes:
        path: The field path inside the scene, e.g. ``cylinders[3].radius`` (empty for
            problems with the file itself).
        message: What is wrong with it, e.g. ``-1.0 must be > 0``.
        file: The scene file, when the scene came from one.
    """

    def __init__(self, path: str, message: str, file: object = None) -> None:
        self.path = path
        self.message = message
        self.file = file
        parts = [str(p) for p in (file, path) if p not in (None, "")]
        super().__init__(": ".join([*parts, message]))


class ConfigError(ApfsaError, ValueError):
    """A setting, override or command-line argument is invalid."""


class UnknownNameError(ConfigError, KeyError):
    """A registry lookup (planner, scenario, controller) found no such name."""

    def __str__(self) -> str:  # KeyError would quote the message.
        return str(self.args[0]) if self.args else ""


class OutputError(ApfsaError, OSError):
    """An output could not be written where it was asked for.

    A full disk, a folder that cannot be written, an output path that names something
    outputs never replace (a symbolic link, a FIFO, a device, a file of another user,
    the input itself), or a run folder another process is writing. It is an
    :class:`OSError` too, so that code catching those still does; ``errno`` is the
    underlying one when there is one.
    """

    def __init__(self, message: str, errno: int | None = None) -> None:
        super().__init__(message)
        if errno is not None:
            self.errno = errno

    def __str__(self) -> str:  # OSError would format "[Errno n] ..." from its args
        return str(self.args[0]) if self.args else ""


class SimulationError(ApfsaError, RuntimeError):
    """The physics diverged (a MuJoCo warning or a non-finite state)."""
