"""Bearer-token auth: every mutating call needs ``Authorization: Bearer <token>``.

Missing token → 401 (with ``WWW-Authenticate: Bearer``), wrong token → 403. The WebSocket
takes the token as ``?token=`` (browsers cannot set headers on a WebSocket).
"""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

bearer = HTTPBearer(auto_error=False, description="the studio token (printed by avstudio serve)")
MISSING_TOKEN = (
    "this call changes data: send 'Authorization: Bearer <token>' "
    "(the token avstudio serve printed, or <data-dir>/token)"
)
WRONG_TOKEN = "wrong token: use the one avstudio serve printed"


def token_ok(request_token: str | None, token: str) -> bool:
    return request_token is not None and secrets.compare_digest(
        request_token.encode(), token.encode()
    )


def require_token(
    request: Request, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
) -> None:
    if credentials is None:
        raise HTTPException(401, MISSING_TOKEN, headers={"WWW-Authenticate": "Bearer"})
    if not token_ok(credentials.credentials, request.app.state.studio.token):
        raise HTTPException(403, WRONG_TOKEN)
