"""The studio's own typed errors, each with the HTTP status it stands for.

Core raises them without knowing about HTTP; `server.web.errors` turns them into answers.
Each carries a message a person can act on.
"""

from __future__ import annotations


class StudioError(Exception):
    status_code = 400


class NotFound(StudioError):
    status_code = 404


class Conflict(StudioError):
    status_code = 409


class Invalid(StudioError):
    status_code = 422


class TooLarge(StudioError):
    status_code = 413
