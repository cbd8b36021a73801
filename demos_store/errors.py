"""The store's typed errors: callers catch these, never bare sqlite3 or OS errors.

Every message names the object involved and, where there is one, the way out, because the
person reading it is usually an operator at the CLI or a REST client, not a developer.
"""


class StoreError(Exception):
    """Base class of every error this package raises on purpose."""


class EpisodeFormatError(StoreError, ValueError):
    """An episode blob or Episode object is malformed (truncated, corrupted, wrong shape...)."""


class NotFoundError(StoreError, LookupError):
    """No episode, scene or fault with that id."""


class ConflictError(StoreError):
    """The id exists already with different content (an id must name one thing forever)."""


class InvalidTransitionError(StoreError):
    """A status change the lifecycle does not allow (e.g. discarding a resolved fault)."""


class ClaimError(StoreError):
    """A fault claim was refused or lost: someone else holds it, or the lease expired."""


class BlobError(StoreError):
    """A committed blob file is missing or does not match its recorded checksum."""


class ReadOnlyStoreError(StoreError):
    """A write to a store opened read-only (a backup, a read-only mount, `avstudio demos list`)."""


class SchemaVersionError(StoreError):
    """The data directory was written by a newer, unknown version of the store."""


class SelectionError(StoreError, ValueError):
    """A dataset selection cannot be met (too few episodes, mismatched dimensions...)."""
