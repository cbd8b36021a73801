"""Fixtures shared across suites (the closed loop's two real processes) and the test tiers.

Two tiers: ``make test`` runs everything; ``make test-fast`` runs the unit tests only,
``-m "not slow and not e2e and not process"``. The `process` marker is given here, by module,
to the tests that start real OS processes (`avstudio serve`, the trainer service, training
workers, routers, kill -9 trials) or train a policy: the seconds each such test spends starting
interpreters and importing torch are what makes the full suite long.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from demos_store.bus import free_endpoint
from tests.closed_loop_support import StudioProcess, TrainerProcess


@pytest.fixture
def closed_loop(tmp_path):
    """(studio, trainer): `avstudio serve` listening on a free loopback Zenoh endpoint and
    `avstudio trainer-service` connected to it with the studio's trainer credentials, each with
    its own data folder; stopped after."""
    endpoint = free_endpoint()
    studio = StudioProcess(tmp_path / "studio", endpoint)
    try:
        trainer = TrainerProcess(
            tmp_path / "trainer", endpoint, studio.credentials / "trainer.json"
        )
    except BaseException:
        studio.stop()
        raise
    try:
        yield studio, trainer
    finally:
        trainer.stop()
        studio.stop()


TESTS = Path(__file__).resolve().parent
PROCESS_MODULES = {
    # the closed loop, a real `avstudio serve` per module, compose's CLI
    "test_closed_loop.py", "test_compose.py", "security/test_http.py",
    "security/test_uploads.py", "security/test_viser_auth.py", "security/test_bus_auth.py",
    "security/test_policy_bundles.py", "security/test_openapi_fuzz.py",
    # trainer service, its workers and training runs
    "trainer/test_service.py", "trainer/test_worker_process.py", "trainer/test_train_run.py",
    "trainer/test_hybrid.py", "trainer/test_experiment.py", "trainer/test_twin_training.py",
    "server/web/test_train_api.py", "server/web/test_train_status.py",
    "server/web/test_train_requirements.py",
    # store writers, readers and racers in their own processes; kill -9 trials
    "demos_store/test_stream_processes.py", "demos_store/test_crash.py",
    "demos_store/test_faults.py", "demos_store/test_outbox.py", "demos_store/test_read_only.py",
    "server/core/test_seeding.py", "server/test_bus_router.py", "twin/test_cli.py",
    # `avstudio perceive --studio` against a real `avstudio serve`; the root's lazy imports
    "twin/perception/test_studio_client.py", "server/test_cli.py",
}  # fmt: skip


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "process: starts real OS processes or trains (part of make test, not make test-fast)",
    )


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.relative_to(TESTS).as_posix() in PROCESS_MODULES:
            item.add_marker(pytest.mark.process)
