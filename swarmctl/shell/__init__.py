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

from swarmctl.shell import commands
from swarmctl.shell.commands import *
from swarmctl.shell.session import Shell, run_session, shell_mission
from swarmctl.shell.sources import LineSource, ListSource, PromptSource, ScriptSource, history_path
from swarmctl.shell.status import format_status, status_line

__all__ = [
    "LineSource", "ListSource", "PromptSource", "ScriptSource", "Shell", "format_status", "history_path",
    "run_session", "shell_mission", "status_line",
]
__all__ += commands.__all__
