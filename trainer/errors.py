"""The trainer's one error root: every error it raises on purpose is a `TrainerError`.

A caller (the studio's HTTP layer, a CLI) catches `TrainerError` to tell "the trainer refused
this, with a message a person can act on" from a bug. The subclasses live beside the code
that raises them and keep their names: `ConfigError` (trainer.config), `JobError`
(trainer.jobs), `ExperimentError` (trainer.experiment_options), `SigningError` (trainer.signing),
`PolicyError` and its kin (trainer.policy_errors), `CancelRefused` (trainer.service_wire),
`TrainingClientError` and its kin (trainer.service_client), `DemosError` (trainer.demos).
Those that are bad input also subclass `ValueError`, so older ``except ValueError`` keeps
working.
"""

from __future__ import annotations


class TrainerError(Exception):
    """Base class of every error the trainer raises on purpose."""
