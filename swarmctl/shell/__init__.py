"""The interactive shell: fly the swarm by hand, one command at a time, while the formation loop keeps its rate.

Layers, so that each can be tested alone:

- **Commands** (:mod:`~swarmctl.shell.commands`): one line of text -> a frozen :class:`Command` value, or a
  :class:`CommandError` whose message is one line. No I/O, no swarm.
- **Execution** (:mod:`~swarmctl.shell.executor`, with :mod:`~swarmctl.shell.flight` and
  :mod:`~swarmctl.shell.missions`): a command -> an action on the fleet, through the same mission steps a
  mission file gives; what it shows of the swarm is in :mod:`~swarmctl.shell.status`.
- **Input** (:mod:`~swarmctl.shell.sources`) and the **session** (:mod:`~swarmctl.shell.session`): lines from a
  terminal, a pipe or a file; whatever ends the session, every vehicle is secured before it returns.
"""

from swarmctl.shell.commands import (
    COMMANDS,
    Abort,
    Altitude,
    Avoidance,
    Command,
    CommandError,
    CommandSpec,
    Formation,
    Heading,
    Help,
    Hold,
    Land,
    Log,
    Move,
    Pause,
    Quit,
    Repulsion,
    Resume,
    RunMission,
    Sleep,
    Spacing,
    Status,
    Takeoff,
    WaitMission,
    WaitSettled,
    completions,
    help_text,
    parse_command,
)
from swarmctl.shell.session import Shell, run_session, shell_mission
from swarmctl.shell.sources import LineSource, ListSource, PromptSource, ScriptSource, history_path, printer
from swarmctl.shell.status import format_status, status_line

__all__ = [
    "COMMANDS", "Abort", "Altitude", "Avoidance", "Command", "CommandError", "CommandSpec", "Formation", "Heading",
    "Help", "Hold", "Land", "LineSource", "ListSource", "Log", "Move", "Pause", "PromptSource", "Quit", "Repulsion",
    "Resume", "RunMission", "ScriptSource", "Shell", "Sleep", "Spacing", "Status", "Takeoff", "WaitMission",
    "WaitSettled", "completions", "format_status", "help_text", "history_path", "parse_command", "printer",
    "run_session", "shell_mission", "status_line",
]
