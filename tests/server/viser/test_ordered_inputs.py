"""A tab's inputs run in the order they arrived, one at a time, and a failing one stops nothing."""

from __future__ import annotations

import asyncio
import threading

from server.viser.ordered_inputs import OrderedInputs
from tests.polling import scaled


def test_inputs_run_in_arrival_order_one_at_a_time():
    inputs = OrderedInputs("test")
    seen: list[int] = []
    running = threading.Lock()

    def handler(event: int) -> None:
        assert running.acquire(blocking=False), "two inputs ran at once"
        seen.append(event)
        running.release()

    async def arrive() -> None:  # as viser's event loop awaits them, message by message
        for i in range(500):
            await inputs.callback(handler)(i)

    asyncio.run(arrive())
    assert inputs.drain(scaled(30))
    assert seen == list(range(500))
    inputs.close()


def test_a_failing_input_does_not_stop_the_ones_behind_it():
    inputs = OrderedInputs("test")
    seen: list[str] = []

    def boom(_) -> None:
        raise RuntimeError("refused")

    async def arrive() -> None:
        await inputs.callback(boom)(None)
        await inputs.callback(seen.append)("after")

    asyncio.run(arrive())
    assert inputs.drain(scaled(30))
    assert seen == ["after"]
    inputs.close()


def test_inputs_after_close_are_dropped():
    inputs = OrderedInputs("test")
    seen: list[str] = []
    inputs.close()
    asyncio.run(inputs.callback(seen.append)("late"))
    inputs._thread.join(scaled(30))
    assert not inputs._thread.is_alive() and seen == []
