"""Background tasks with one owner: :class:`BackgroundTasks` starts them, hears how each ended, and ends them."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine, Iterator
from typing import Any

from swarmctl.tasks import cancel_and_wait

__all__ = ["BackgroundTasks"]


class BackgroundTasks:
    """The owner of tasks started in the background: :meth:`stop` cancels and awaits every one still running.

    A task that ends with an error (not cancelled) is reported to ``on_error(task, error)`` when it ends."""

    def __init__(self, on_error: Callable[[asyncio.Task[None], BaseException], None]) -> None:
        self._on_error = on_error
        self._tasks: set[asyncio.Task[None]] = set()

    def spawn(self, coro: Coroutine[Any, Any, None], name: str | None = None) -> asyncio.Task[None]:
        task = asyncio.create_task(coro, name=name)
        self._tasks.add(task)
        task.add_done_callback(self.done)
        return task

    def done(self, task: asyncio.Task[None]) -> None:
        """How a task ended (the callback of every task spawned here; others may be watched with it too)."""
        self._tasks.discard(task)
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None:
            self._on_error(task, exc)

    def __iter__(self) -> Iterator[asyncio.Task[None]]:
        return iter(list(self._tasks))

    def __len__(self) -> int:
        return len(self._tasks)

    def take(self) -> list[asyncio.Task[None]]:
        """Every task still owned here, handed over (the caller ends them)."""
        tasks = list(self._tasks)
        self._tasks.clear()
        return tasks

    async def stop(self) -> list[BaseException]:
        """Cancel every task and wait until each has ended; the errors of those that failed (not cancelled)."""
        return await cancel_and_wait(self.take())
