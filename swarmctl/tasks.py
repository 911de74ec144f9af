"""Ending tasks without losing what they say: cancel, wait, and give back their errors.

``asyncio.wait`` is used on purpose instead of ``await task`` inside ``suppress(CancelledError)``: a wait
raises CancelledError only when the *waiting* task is cancelled, so a caller that is itself being cancelled
(Ctrl-C, ``abort``) stops waiting at once instead of swallowing its own cancellation and going on.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterable
from typing import Any

__all__ = ["cancel_and_wait", "task_error", "wait_done"]


def task_error(task: asyncio.Future[Any]) -> BaseException | None:
    """The exception a finished task ended with (None if it returned or was cancelled); marks it retrieved."""
    if not task.done() or task.cancelled():
        return None
    return task.exception()


async def wait_done(tasks: Iterable[asyncio.Future[Any]]) -> list[BaseException]:
    """Wait until every task has ended (never raising their errors); their errors, in order.

    Cancellation of the caller propagates: the tasks are left as they are."""
    pending = [t for t in tasks if t is not None]
    if pending:
        await asyncio.wait(pending)
    return [e for e in (task_error(t) for t in pending) if e is not None]


async def cancel_and_wait(tasks: Iterable[asyncio.Future[Any]]) -> list[BaseException]:
    """Cancel the tasks and wait until they have ended; the errors of those that failed (not cancelled)."""
    chosen = [t for t in tasks if t is not None]
    for task in chosen:
        task.cancel()
    return await wait_done(chosen)
