"""What a method's demo selection needs from a store and what the store has, in operator words.

One computation for both sides of a training job, so they cannot disagree: the studio's
preflight (``GET /api/train/requirements``, the start page says it before submit) and the
trainer's own check before it builds the dataset (`trainer.demos.from_store`, whose refusal is
the job's error). The counting is `demos_store.datasets.select_ids`, the very selection
`build_dataset` makes: parts in order, oldest episodes first, no episode twice.

A job's demo *selection* is one of `SELECTIONS`:

- ``config``: the method config's parts, each filled in full (strict: too few is a refusal);
- ``available``: the config's parts, whatever the store has of each, up to their limits;
- ``accepted``: every accepted VR and AV demo;
- ``faults``: every accepted AV fault-clearance demo.

Every selection of a method that learns from demos needs at least one episode.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal, Protocol

from trainer.demos import DemosError

Selection = Literal["config", "available", "accepted", "faults"]
SELECTIONS: tuple[str, ...] = ("config", "available", "accepted", "faults")
METHOD_NAMES = {"rl": "RL", "rl_il": "RL-IL", "ref": "REF"}
_PRESETS: dict[str, list[dict[str, Any]]] = {
    "accepted": [{"mode": "vr", "status": "accepted"}, {"mode": "av", "status": "accepted"}],
    "faults": [{"mode": "av", "status": "accepted", "fault": True}],
}


class SelectionPart(Protocol):
    """A config's `DemoSelection` (or anything shaped like it)."""

    mode: str
    status: str
    fault: bool | None
    limit: int | None


def method_name(method: str | None) -> str:
    """``ref`` → ``REF``; an unknown config name as it is; None → "this selection"."""
    if method is None:
        return "this selection"
    return METHOD_NAMES.get(method, method)


def selection_demos(
    selection: str, config_demos: Sequence[SelectionPart]
) -> tuple[list[dict[str, Any]], bool]:
    """The parts (as ``DemoSelection`` dicts) and strictness a selection means for a config."""
    if selection not in SELECTIONS:
        raise DemosError(f"unknown demo selection {selection!r}: one of {', '.join(SELECTIONS)}")
    if selection in _PRESETS:
        return [dict(p) for p in _PRESETS[selection]], False
    parts = [
        {"mode": p.mode, "status": p.status, "fault": p.fault, "limit": p.limit}
        for p in config_demos
    ]
    return parts, selection == "config"


def part_label(mode: str, status: str, fault: bool | None) -> str:
    """Plural noun phrase an operator knows, e.g. "accepted random-scene VR demos"."""
    nouns: dict[bool | None, str]
    if mode == "rollout":
        nouns = {None: "policy rollouts"}
    elif mode == "vr":
        nouns = {None: "VR demos", False: "random-scene VR demos", True: "VR fault-clearance demos"}
    else:
        nouns = {
            None: "AV demos",
            False: "AV demos outside faults",
            True: "AV fault-clearance demos",
        }
    return f"{status} {nouns.get(fault, nouns[None])}"


@dataclass(frozen=True)
class PartCount:
    """One part of a selection: what it asks for (``limit``, None: all) and what it gets."""

    mode: str
    status: str
    fault: bool | None
    limit: int | None
    have: int

    @property
    def missing(self) -> int:
        return 0 if self.limit is None else max(self.limit - self.have, 0)

    @property
    def label(self) -> str:
        return part_label(self.mode, self.status, self.fault)

    def asks(self) -> str:
        return f"{self.limit} {self.label}" if self.limit is not None else f"all {self.label}"


@dataclass(frozen=True)
class Requirements:
    """A method's selection against one store: ready or not, and a sentence saying why."""

    method: str | None
    selection: str
    uses_demos: bool
    strict: bool
    parts: tuple[PartCount, ...]

    @property
    def total(self) -> int:
        return sum(p.have for p in self.parts)

    @property
    def ready(self) -> bool:
        """The trainer will take it: no demos needed, or some and (strict) every part full."""
        if not self.uses_demos:
            return True
        full = not self.strict or all(p.missing == 0 for p in self.parts)
        return self.total > 0 and full

    @property
    def message(self) -> str:
        name = method_name(self.method)
        if not self.uses_demos:
            return f"{name} needs no demos: it learns from the twin's reward alone."
        if self.strict and not self.ready:
            short = [p for p in self.parts if p.missing]
            needs = "; ".join(
                f"{p.limit} {p.label} (you have {p.have}: record {p.missing} more)" for p in short
            )
            tail = (
                f"Or train on what there is ({_demos(self.total)})."
                if self.total
                else "You have no demos for it yet: record some first, or train RL (no demos)."
            )
            return f"{name} needs {needs}. {tail}"
        if not self.ready:
            asks = " and ".join(p.asks() for p in self.parts)
            return (
                f"{name} needs at least one demo ({asks}); you have none: record one first, "
                "or train RL, which needs none."
            )
        if self.strict:
            asks = " and ".join(p.asks() for p in self.parts)
            return f"{name} trains on {asks}: the store has them all."
        got = " and ".join(
            f"{p.have} of {p.limit} {p.label}" if p.limit is not None else f"{p.have} {p.label}"
            for p in self.parts
        )
        return f"{name} trains on what there is: {got} ({_demos(self.total)} in all)."

    def view(self) -> dict[str, Any]:
        """JSON for the API: the parts with their ``missing`` counts, ``ready``, ``message``."""
        return {
            "method": self.method,
            "selection": self.selection,
            "uses_demos": self.uses_demos,
            "strict": self.strict,
            "ready": self.ready,
            "total": self.total,
            "message": self.message,
            "parts": [{**asdict(p), "missing": p.missing, "label": p.label} for p in self.parts],
        }


def _demos(n: int) -> str:
    return f"{n} demo" if n == 1 else f"{n} demos"


def count_parts(store: Any, parts: Iterable[SelectionPart]) -> tuple[PartCount, ...]:
    """What a `DemoStore` gives each part, exactly as `build_dataset` would take them."""
    from demos_store import EpisodeFilter, Part
    from demos_store.datasets import select_ids

    parts = list(parts)
    selection = [
        Part(EpisodeFilter(mode=p.mode, status=p.status, has_fault=p.fault), p.limit) for p in parts
    ]
    _, summary = select_ids(store, selection, strict=False)
    return tuple(
        PartCount(p.mode, p.status, p.fault, p.limit, int(s["taken"]))
        for p, s in zip(parts, summary, strict=True)
    )


def check(
    store: Any,
    parts: Sequence[SelectionPart],
    *,
    strict: bool = True,
    method: str | None = None,
    uses_demos: bool = True,
    selection: str = "config",
) -> Requirements:
    """Count a selection's parts in `store` (a `DemoStore`); see `Requirements`."""
    counted = count_parts(store, parts) if uses_demos else ()
    return Requirements(method, selection, uses_demos, strict, counted)
