"""The typed errors of the policy registry; every message says what to do."""

from __future__ import annotations

from trainer.errors import TrainerError

CONVERT_COMMAND = "avstudio policies convert --data-dir <data dir>"


class PolicyError(TrainerError, ValueError):
    """Base of every registry problem; the message says what to do."""


class PolicyNotFoundError(PolicyError, KeyError):
    """No such version (or no active version)."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0]) if self.args else "policy not found"


class PolicyDamagedError(PolicyError):
    """A version's files are missing, unreadable, or not what its meta.json says."""


class PolicyConflictError(PolicyError):
    """A version name already holds other weights."""


class PolicyLegacyError(PolicyError):
    """A version stored in the old SB3 `policy.zip` form (pickled code): convert it first."""


class PolicyBundleError(PolicyError):
    """A bundle from the bus that is malformed, oversized, or carries code; refused."""


class PolicySignatureError(PolicyBundleError):
    """A bundle that is unsigned, signed by another key, or changed after it was signed."""
