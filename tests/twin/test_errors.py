"""The twin has one error root: every refusal of input is a `TwinError` (and a `ValueError`)."""

from __future__ import annotations

import pytest

from twin.env_config import EnvConfigError
from twin.errors import TwinError
from twin.npz import NpzError
from twin.parts import PartError
from twin.perception.errors import PerceptionError
from twin.scene import parse_parts
from twin.snapshot_check import SnapshotError


@pytest.mark.parametrize(
    "cls", [PartError, EnvConfigError, SnapshotError, NpzError, PerceptionError]
)
def test_every_typed_error_has_the_one_root(cls: type[Exception]) -> None:
    assert issubclass(cls, TwinError)
    assert issubclass(cls, ValueError)  # callers that catch ValueError keep working


@pytest.mark.parametrize("parts", ["rod:x", {"rod": -1}, {}])
def test_a_bad_part_list_is_a_part_error(parts: object) -> None:
    with pytest.raises(PartError):
        parse_parts(parts)
