"""The recorder's human-time field: record start → last step, the same on every retry."""

from __future__ import annotations

import numpy as np

from server.core.recorder import Recorder


def _step(recorder: Recorder, wall_time: float) -> None:
    recorder.add(
        np.zeros(6), np.zeros(4), 0.0, False, False, {}, np.zeros(7),
        latency=0.0, label=-1, source="keyboard", wall_time=wall_time,
    )  # fmt: skip


def test_recording_seconds_run_from_the_start_to_the_last_step() -> None:
    recorder = Recorder(np.zeros(4), np.zeros(7))
    recorder.started_at = 1000.0  # the press of Record
    for t in (1002.5, 1003.0, 1007.25):
        _step(recorder, t)
    first = recorder.episode(control_dt=0.05, mode="vr", operator="ana", extra={"session_id": "s"})
    again = recorder.episode(control_dt=0.05, mode="vr", operator="ana", extra={"session_id": "s"})
    assert first.extra["recording_s"] == 7.25 and first.extra["session_id"] == "s"
    assert first.extra == again.extra  # a retried store writes the same figure
    assert first.duration == 4.75  # first → last step only: the lead-in is not in it
