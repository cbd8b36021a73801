"""A training job's demos, checked before it is submitted: what the method needs, what there is.

``GET /api/train/requirements`` answers from here, ``GET /api/train/methods`` lists the
methods (`trainer.methods`: every ``configs/*.yaml`` with its description), and ``POST
/api/train`` refuses an unknown method and turns a request's ``selection`` into the job's
``demos`` and ``strict_demos`` here. They use the trainer's own
code (`trainer.jobs.resolve_config` on the method configs, `trainer.demo_requirements` on the
studio's store), the same the trainer service runs before it builds the dataset, so the start
page and the trainer cannot disagree about the counts. The configs are this install's
``configs/`` (the trainer service's default too).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from server.core.errors import Invalid

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def methods(configs_dir: Path = CONFIGS) -> list[dict[str, Any]]:
    """Every method this install's configs offer: name, one-line description, algorithm."""
    from trainer.methods import list_methods

    return [m.view() for m in list_methods(configs_dir)]


def check_method(method: str, configs_dir: Path = CONFIGS) -> None:
    """`Invalid`, naming the valid methods, unless `configs_dir` has a config for `method`."""
    from trainer.methods import unknown_method_message

    unknown = unknown_method_message(method, configs_dir)
    if unknown is not None:
        raise Invalid(unknown)


def method_config(method: str, configs_dir: Path = CONFIGS) -> Any:
    """The `TrainerConfig` a job of `method` runs with no changes; `Invalid` if unknown."""
    check_method(method, configs_dir)  # before torch, with the valid names
    from trainer.jobs import JobError, JobSpec, resolve_config  # here: torch (seconds)

    try:
        return resolve_config(JobSpec.model_validate({"method": method}), configs_dir)
    except JobError as exc:
        raise Invalid(str(exc)) from None


def _selection(config: Any, selection: str) -> tuple[list[Any], bool]:
    from trainer.config import DemoSelection
    from trainer.demo_requirements import DemosError, selection_demos

    try:
        parts, strict = selection_demos(selection, config.demos)
    except DemosError as exc:
        raise Invalid(str(exc)) from None
    return [DemoSelection(**p) for p in parts], strict


def requirements(
    store: Any, method: str, selection: str = "config", configs_dir: Path = CONFIGS
) -> dict[str, Any]:
    """What `method` with `selection` needs and what `store` has (`Requirements.view`)."""
    from trainer.demo_requirements import check

    config = method_config(method, configs_dir)
    parts, strict = _selection(config, selection) if config.uses_demos else ([], True)
    found = check(
        store,
        parts,
        strict=strict,
        method=method,
        uses_demos=config.uses_demos,
        selection=selection,
    )
    return found.view()


def resolve_request(request: dict[str, Any], configs_dir: Path = CONFIGS) -> dict[str, Any]:
    """A train request with its ``selection`` made concrete: ``demos`` and ``strict_demos``.

    ``config`` leaves the method's own selection (strict); the others replace it. A method
    without demos (RL) ignores the selection. ``demos`` and ``selection`` together, or a
    method this install has no config for: `Invalid`.
    """
    check_method(request["method"], configs_dir)
    selection = request.get("selection")
    if selection is None:
        return request
    if request.get("demos") is not None:
        raise Invalid("give either demos (explicit parts) or selection, not both")
    config = method_config(request["method"], configs_dir)
    if not config.uses_demos or selection == "config":
        return request
    parts, strict = _selection(config, selection)
    return {**request, "demos": [p.model_dump() for p in parts], "strict_demos": strict}
