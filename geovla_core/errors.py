"""The exception hierarchy. Every error geovla raises on purpose derives from :class:`GeovlaError`,
so the CLI can print it as one sentence instead of a traceback."""

from __future__ import annotations


class GeovlaError(Exception):
    """Base class of all errors raised deliberately by geovla."""


class ValidationError(GeovlaError, ValueError):
    """An input value (trajectory, state, record field) has the wrong shape, type or value."""


class TrajectoryError(ValidationError):
    """A trajectory is malformed: wrong shape, non-finite values or a bad interval."""


class PluginError(GeovlaError):
    """A plugin failed to import, to register, or is incompatible (raised in strict mode)."""


class RegistrationError(PluginError):
    """A plugin registered something wrongly (bad name, duplicate, not callable)."""


class UnknownNameError(GeovlaError, KeyError):
    """A registry was asked for a name nobody registered; the message lists the known names."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0]) if self.args else ""


class MapError(GeovlaError):
    """A road map file is broken or unsupported; the message names the file and the element id."""


class DatasetError(GeovlaError):
    """A dataset on disk is malformed: the message names the file, the line or the field."""


class ConfigError(GeovlaError):
    """A configuration file or override is invalid."""


class OutputError(GeovlaError):
    """An output location cannot be written: it exists without --overwrite, holds other files, or is not
    a folder."""


class GeovlaWarning(UserWarning):
    """Something was read or resumed in a way the user should know about (the CLI prints it as one line)."""
