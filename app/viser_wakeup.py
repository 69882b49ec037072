"""A lost wakeup in viser 1.1.1's message buffer, mended: a page that stops updating for good.

viser's ``AsyncMessageBuffer.push`` runs in whichever thread writes a handle (here the frame thread
and the callback pool) and calls ``message_event.set()`` there, on an ``asyncio.Event`` that belongs
to the server's event loop, before it also schedules ``set`` on that loop. ``asyncio.Event`` is not
thread-safe. If the push lands while the loop's sender is inside ``Event.wait()``, between the test
of the flag and the registration of its waiter, the flag is set with nobody to wake; the sender then
waits on a flag that is already set, every later ``set()`` sees it set and does nothing, and only
the sender's own ``clear()`` (after a wakeup that never comes) could reset it. That connection (or,
for the broadcast buffer, every connection's scene) receives nothing more while the server runs on.

The mend: each buffer's ``message_event`` sets itself only on its own loop. From any other thread,
``set()`` is handed to the loop with ``call_soon_threadsafe``, which is what viser does next anyway.
``install()`` applies it to every buffer built afterwards; it must run before the ``ViserServer``.
"""

from __future__ import annotations

import asyncio
from asyncio import AbstractEventLoop

from viser.infra import _async_message_buffer

_Buffer = _async_message_buffer.AsyncMessageBuffer


class LoopBoundEvent(asyncio.Event):
    """An ``asyncio.Event`` whose ``set()`` may be called from any thread: it runs on ``loop``."""

    def __init__(self, loop: AbstractEventLoop) -> None:
        super().__init__()
        self.owner = loop

    def set(self) -> None:
        try:
            running = asyncio.get_running_loop()
        except RuntimeError:
            running = None
        if running is self.owner:
            super().set()
            return
        try:
            self.owner.call_soon_threadsafe(super().set)
        except RuntimeError:
            pass  # the loop is closed (the server stopped): nobody waits any more


_viser_init = _Buffer.__init__


def _init_with_loop_bound_event(self, *args, **kwargs) -> None:
    _viser_init(self, *args, **kwargs)
    self.message_event = LoopBoundEvent(self.event_loop)


def install() -> None:
    """Every ``AsyncMessageBuffer`` built from now on wakes its sender only from its own loop. Idempotent."""
    _Buffer.__init__ = _init_with_loop_bound_event  # type: ignore[method-assign]  # the mend is this replacement


def installed() -> bool:
    return _Buffer.__init__ is _init_with_loop_bound_event
