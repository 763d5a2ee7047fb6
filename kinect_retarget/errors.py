"""The project's exception hierarchy: every error a user can cause derives from KinectRetargetError."""

from __future__ import annotations


class KinectRetargetError(Exception):
    """Base of every error this project raises on purpose.

    Messages say what went wrong and, where possible, what to do about it.
    """


class FormatError(KinectRetargetError):
    """A file or message that does not follow its format.

    ``path`` and ``line`` (1-based) locate the problem when they are known.
    """

    def __init__(self, reason: str, *, path: object = None, line: int | None = None):
        self.reason = reason
        self.path = None if path is None else str(path)
        self.line = line
        where = ""
        if self.path is not None:
            where = self.path if line is None else f"{self.path}:{line}"
            where += ": "
        elif line is not None:
            where = f"line {line}: "
        super().__init__(where + reason)


class ConfigError(KinectRetargetError):
    """A setting, preset or command-line option that cannot be used as given."""


class RigError(KinectRetargetError):
    """An armature that does not fit what was asked of it (missing bones, no match)."""


class ReaderError(KinectRetargetError):
    """The reader subprocess or one of its sources failed."""


class DeviceError(ReaderError):
    """A sensor, its SDK or its driver is missing or refused to work."""


class ModelError(KinectRetargetError):
    """A classifier or reference model file that cannot be loaded."""

