"""``/api/policies``: trained policy versions (``trainer.policies.PolicyRegistry``)."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from server.core.errors import Conflict, NotFound
from server.web.auth import require_token
from server.web.models import PolicyModel
from server.web.openapi_docs import GATED, errors
from server.web.routes import StudioDep, Version
from trainer.policy_errors import PolicyDamagedError, PolicyLegacyError

router = APIRouter(prefix="/policies", tags=["policies"])


def _view(info) -> dict:
    return {
        "version": info.version,
        "method": info.method,
        "created_at": info.created_at,
        "metrics": info.metrics,
        "active": info.active,
    }


@router.get("", response_model=list[PolicyModel])
def list_policies(studio: StudioDep):
    registry = studio.policies
    return [] if registry is None else [_view(i) for i in registry.list()]


@router.post(
    "/{version}/activate",
    response_model=PolicyModel,
    dependencies=[Depends(require_token)],
    responses=errors(*GATED, 404, 409, 422),
)
def activate(studio: StudioDep, version: Version):
    registry = studio.policies
    if registry is None:
        raise NotFound("this studio has no policy registry (trainer not installed)")
    try:
        info = registry.activate(version)
    except (PolicyLegacyError, PolicyDamagedError) as exc:  # its files: the message says why
        raise Conflict(str(exc)) from None
    except ValueError as exc:  # a malformed or unknown version name
        raise NotFound(str(exc)) from None
    studio.policy_changed()  # viser previews switch to it
    return _view(info)
