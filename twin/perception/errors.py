"""The one error type of the perception package."""


class PerceptionError(ValueError):
    """An input of the perception pipeline cannot be used; the message says why and what to do."""
