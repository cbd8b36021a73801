"""The one error type of the perception package (a `TwinError`, the twin's root)."""

from twin.errors import TwinError


class PerceptionError(TwinError, ValueError):
    """An input of the perception pipeline cannot be used; the message says why and what to do."""
