"""Exception types.  Messages are one sentence that names the file, key or option at fault."""

from __future__ import annotations


class UmrError(Exception):
    """Base class of every error umr-pin raises on purpose (the CLI prints it in one line, exit 2)."""


class InputError(UmrError, ValueError):
    """A user-supplied file or value is malformed: the message names it and says what was expected."""


class ConfigError(InputError):
    """A configuration file or option is invalid (unknown key, unknown joint, bad type)."""


class RobotNotFoundError(UmrError, KeyError):
    """A robot id is not in the registry and is not a path to a description file."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class SolverError(UmrError, RuntimeError):
    """A numerical stage failed in a way that no fallback could absorb."""
