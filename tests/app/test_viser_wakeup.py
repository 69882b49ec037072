"""viser's message buffer loses a wakeup when a push from another thread lands inside the sender's wait.

The interleaving is forced, not waited for: the sender's ``Event.wait()`` is paused just after it
has found the flag clear, and a push runs to completion in another thread meanwhile (what a thread
switch there does). With viser's own event the message is never sent (the negative control: it
fails the day viser mends this itself, and the mend can go); with ``LoopBoundEvent`` it is.
"""

from __future__ import annotations

import asyncio
import threading
import time

from viser._messages import GuiUpdateMessage
from viser.infra._async_message_buffer import AsyncMessageBuffer

from exoffc_app import viser_wakeup


def sent_after_a_push_inside_the_wait(event_kind: str, within_s: float = 2.0) -> bool:
    """Whether the sender sends a message pushed while it is between the flag test and its waiter."""
    loop = asyncio.new_event_loop()
    buffer = AsyncMessageBuffer(loop, persistent_messages=False)
    buffer.message_event = asyncio.Event() if event_kind == "viser" else viser_wakeup.LoopBoundEvent(loop)
    event = buffer.message_event
    pushed, sent = threading.Event(), threading.Event()
    bound_get_loop = event._get_loop  # Event.wait(): flag test, then _get_loop().create_future(), then the waiter

    def push_from_another_thread_first():
        if not pushed.is_set():
            pusher = threading.Thread(target=lambda: buffer.push(GuiUpdateMessage(uuid="u", updates={"value": 1})))
            pusher.start()
            pusher.join()
            pushed.set()
        return bound_get_loop()

    event._get_loop = push_from_another_thread_first  # type: ignore[method-assign]  # the forced interleaving

    async def send():
        async for window in buffer.window_generator(0):
            if window:
                sent.set()
                return

    sender = threading.Thread(target=lambda: loop.run_until_complete(send()), daemon=True)
    sender.start()
    try:
        assert pushed.wait(5.0), "the sender waited on the empty buffer (the interleaving happened)"
        return sent.wait(within_s)
    finally:
        buffer.set_done()
        sender.join(5.0 if sent.is_set() else 0.5)  # a parked sender never wakes: a daemon thread, left
        if not sender.is_alive():
            loop.close()


def test_viser_s_own_event_loses_the_wakeup() -> None:
    assert not sent_after_a_push_inside_the_wait("viser")


def test_the_loop_bound_event_sends_the_message() -> None:
    assert sent_after_a_push_inside_the_wait("loop-bound")


def test_set_from_another_thread_runs_on_the_loop() -> None:
    loop = asyncio.new_event_loop()
    event = viser_wakeup.LoopBoundEvent(loop)
    seen: list[bool] = []
    runner = threading.Thread(target=loop.run_forever, daemon=True)
    runner.start()
    try:
        event.set()  # from this thread: only scheduled
        deadline = time.monotonic() + 5.0
        while not event.is_set() and time.monotonic() < deadline:
            time.sleep(0.01)
        loop.call_soon_threadsafe(lambda: seen.append(event.is_set()))
        time.sleep(0.1)
        assert seen == [True]
    finally:
        loop.call_soon_threadsafe(loop.stop)
        runner.join(5.0)
        loop.close()
    event.set()  # a closed loop: nothing to wake, and no error


def test_the_dashboard_s_server_buffers_use_it() -> None:
    from exoffc_app.server import Dashboard
    from exoffc_core.runtime.clock import FakeClock
    from exoffc_core.runtime.process import InThreadClient, LoopConfig, build_loop

    loop = build_loop(LoopConfig(history_seconds=1.0), clock=FakeClock())
    dashboard = Dashboard(InThreadClient(loop, start=False), host="127.0.0.1", port=0)
    try:
        assert viser_wakeup.installed()
        buffer = dashboard.server._websock_server._broadcast_buffer
        assert isinstance(buffer.message_event, viser_wakeup.LoopBoundEvent)
        assert buffer.message_event.owner is buffer.event_loop
    finally:
        dashboard.close()
