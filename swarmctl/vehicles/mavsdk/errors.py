"""The one place MAVSDK's exceptions become ours (:mod:`swarmctl.errors`), keeping MAVSDK's result name."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Iterator

from mavsdk.asyncio import MavsdkConnectionError, MavsdkError

from swarmctl.errors import BackendError, CommandRefused, ConfigError, ConnectError, NoAnswer, SwarmError

__all__ = ["map_mavsdk_error", "mavsdk_call_errors", "mavsdk_errors"]

_LINK_RESULTS = frozenset({"NO_SYSTEM", "CONNECTION_ERROR"})
_TIMEOUT_RESULTS = frozenset({"TIMEOUT"})


def map_mavsdk_error(exc: BaseException, vehicle: str, what: str) -> SwarmError:
    """Our error for a MAVSDK exception raised while doing ``what`` on ``vehicle``; keeps MAVSDK's result name.

    ``ActionError`` / ``OffboardError`` / ``TelemetryError`` (anything with a ``.result`` enum): TIMEOUT ->
    NoAnswer (a CommandTimeout: never acknowledged, safe to ask again), NO_SYSTEM / CONNECTION_ERROR -> BackendError (link), everything else (COMMAND_DENIED, BUSY,
    NO_SETPOINT_SET, FAILED, ...) -> CommandRefused. ``MavsdkConnectionError``: BIND_ERROR -> ConfigError (port in
    use), a bad URL -> ConfigError, otherwise ConnectError.
    """
    if isinstance(exc, MavsdkConnectionError):
        text = str(exc)
        if "BIND_ERROR" in text:
            return ConfigError(f"{vehicle}: cannot listen for {what}: port already in use (BIND_ERROR)")
        if "URL_INVALID" in text or "INVALID" in text:
            return ConfigError(f"{vehicle}: MAVSDK rejected {what}: {text}")
        return ConnectError(f"{what} failed: {text}", vehicle)
    result = getattr(exc, "result", None)
    name = getattr(result, "name", None)
    if name is None:
        return BackendError(f"{what} failed: {type(exc).__name__}: {exc}", vehicle)
    if name in _TIMEOUT_RESULTS:
        return NoAnswer(f"{what}: no answer ({name})", vehicle)
    if name in _LINK_RESULTS:
        return BackendError(f"{what} failed, link down: {name}", vehicle)
    return CommandRefused(f"{what} refused: {name}", vehicle)


@contextlib.contextmanager
def mavsdk_call_errors(vehicle: str, what: str) -> Iterator[None]:
    """Map every MAVSDK exception the body raises into swarmctl.errors (a call that does not wait)."""
    try:
        yield
    except MavsdkError as exc:
        raise map_mavsdk_error(exc, vehicle, what) from exc
    except (RuntimeError, ValueError) as exc:  # e.g. a plugin used after the core was destroyed
        raise BackendError(f"{what}: {exc}", vehicle) from exc


@contextlib.asynccontextmanager
async def mavsdk_errors(vehicle: str, what: str, timeout_s: float) -> AsyncIterator[None]:
    """Bound the body by ``timeout_s`` and map every MAVSDK exception (and the timeout) into swarmctl.errors."""
    try:
        async with asyncio.timeout(timeout_s):
            with mavsdk_call_errors(vehicle, what):
                yield
    except TimeoutError as exc:
        raise NoAnswer(f"{what}: no answer within {timeout_s:g} s", vehicle) from exc

