"""The studio's one error root, `StudioError`, and its kinds, each with the HTTP status it
stands for.

Core raises them without knowing about HTTP; `server.web.errors` turns them (and the roots of
demos_store, twin and trainer) into answers. Each carries a message a person can act on.
Subclasses elsewhere in core: `StorageUnavailable` (server.core.storage), `Unavailable`
(server.core.jobs), `TeleopError` (server.core.teleop), `HandoffError` (server.core.handoff).
"""

from __future__ import annotations


class StudioError(Exception):
    """Base class of every error the studio raises on purpose (400 unless a kind says else)."""

    status_code = 400


class NotFound(StudioError):
    status_code = 404


class Conflict(StudioError):
    status_code = 409


class Invalid(StudioError):
    status_code = 422


class TooLarge(StudioError):
    status_code = 413
