"""The one exception tree of swarmctl.

Everything the CLI can report to a user derives from :class:`SwarmError`; the CLI prints ``str(exc)`` as one
line and exits with ``exc.exit_code``. Errors of dependencies (MAVSDK, pymavlink, YAML) are mapped into these
in exactly one place each, with ``raise ... from exc``.
"""

from __future__ import annotations


class SwarmError(Exception):
    """Base of every error swarmctl reports to a user."""

    exit_code = 1


class ConfigError(SwarmError, ValueError):
    """A parameter, option or argument that is not allowed (bad input: exit code 2)."""

    exit_code = 2


class MissionError(ConfigError):
    """A mission file that cannot be flown; the message names the file, the line and what is allowed."""


class BackendError(SwarmError):
    """A vehicle backend failed: connection, command refused, timeout. ``vehicle`` names the vehicle."""

    def __init__(self, message: str, vehicle: str | None = None, detail: str | None = None) -> None:
        said = f"{message} ({detail})" if detail else message
        super().__init__(f"{vehicle}: {said}" if vehicle else said)
        self.vehicle = vehicle
        self.general = message
        """What went wrong without this vehicle's own particulars (its name, and ``detail``: its sysid and
        address, say): the same text for every vehicle that failed alike, so a plural line groups them."""


class ConnectError(BackendError):
    """A vehicle did not come up (no heartbeat, not ready) within its timeout."""


class NotWaitedFor(ConnectError):
    """A vehicle no longer waited for because another has failed already: nothing flies without every one."""


class CommandRefused(BackendError):
    """A vehicle refused a command (arm, takeoff, offboard start, ...)."""


class CommandTimeout(BackendError):
    """A vehicle did not answer a command, or did not do what it acknowledged, within its timeout."""


class NoAnswer(CommandTimeout):
    """A command was never acknowledged (MAVSDK's TIMEOUT, or our own bound on the request): it may not have
    arrived at all, so asking again is safe. A command acknowledged but not carried out in time (a climb that
    did not end) is a plain :class:`CommandTimeout`, never retried."""


class SafetyAbort(SwarmError):
    """The safety policy stopped the mission; ``action`` (hold or land) is what every vehicle is told to do."""

    def __init__(self, message: str, action: str = "land") -> None:
        super().__init__(message)
        self.action = action


def describe_error(exc: BaseException) -> str:
    """A one-line reason for ``exc`` that is never empty: its message, else its type (``TimeoutError``)."""
    text = str(exc).strip()
    if not text:
        return type(exc).__name__
    if not isinstance(exc, SwarmError) and not isinstance(exc, OSError):
        return f"{type(exc).__name__}: {text}"
    return text
