"""Errors meant for people: each names the parameter, its value, its unit and what is allowed."""

__all__ = ["TwipError", "RobotError", "InputError", "BuildError", "MissingExtraError", "InternalError"]


class TwipError(Exception):
    """Base class of the toolkit's errors; the CLI prints the message and exits with status 2."""


class RobotError(TwipError, ValueError):
    """A robot file or parameter set is invalid."""


class InputError(TwipError, ValueError):
    """A value given by the user (vector, time step, controller setting) is invalid."""


class BuildError(TwipError, RuntimeError):
    """The generated C cannot be compiled or loaded."""


class MissingExtraError(TwipError, ImportError):
    """An optional dependency is not installed; the message names the extra that brings it."""


class InternalError(TwipError, RuntimeError):
    """A check of the toolkit's own results failed (a bug, not an answer): the message says which."""
