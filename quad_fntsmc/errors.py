"""One exception hierarchy for the whole package.

Messages are built first, then raised (``msg = f'...'; raise ConfigError(msg)``).
"""


class QuadFntsmcError(Exception):
    """Base class of every error this package raises on purpose."""


class ConfigError(QuadFntsmcError, ValueError):
    """A parameter, gain, vehicle, scenario or YAML value is invalid.

    The message names the field and the allowed range.
    """


class LinkError(QuadFntsmcError, RuntimeError):
    """A link to an autopilot or another process failed (unreachable, malformed data)."""
