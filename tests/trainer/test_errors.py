"""The trainer has one error root: a caller that catches `TrainerError` catches them all."""

from __future__ import annotations

import pytest

from trainer.config import ConfigError
from trainer.demos import DemosError, check_demos
from trainer.errors import TrainerError
from trainer.experiment import ExperimentError
from trainer.jobs import JobError
from trainer.policy_errors import PolicyError, PolicyNotFoundError, PolicySignatureError
from trainer.service_client import JobRejectedError, TrainerUnavailableError, TrainingClientError
from trainer.service_wire import CancelRefused
from trainer.signing import BadSignatureError, SigningError

ROOTED = [
    ConfigError,
    DemosError,
    ExperimentError,
    JobError,
    PolicyError,
    PolicyNotFoundError,
    PolicySignatureError,
    TrainingClientError,
    TrainerUnavailableError,
    JobRejectedError,
    CancelRefused,
    SigningError,
    BadSignatureError,
]


@pytest.mark.parametrize("cls", ROOTED, ids=lambda c: c.__name__)
def test_every_typed_error_has_the_one_root(cls: type[Exception]) -> None:
    assert issubclass(cls, TrainerError)


def test_bad_demos_raise_the_typed_error_not_a_bare_value_error() -> None:
    with pytest.raises(DemosError, match="lack field"):
        check_demos(object(), observation_space=None, action_space=None)  # type: ignore[arg-type]
