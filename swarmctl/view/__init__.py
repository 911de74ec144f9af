"""A live local web view of the swarm (``--view``): the plan of the formation, pushed over WebSocket, with the
shell's commands one click away. See :mod:`swarmctl.view.server`."""

from swarmctl.view.server import PAGE_COMMANDS, ViewAddress, ViewServer, check_bind, parse_view_address

__all__ = ["PAGE_COMMANDS", "ViewAddress", "ViewServer", "check_bind", "parse_view_address"]
