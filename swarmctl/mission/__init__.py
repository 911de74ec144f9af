"""Missions: the typed mission (:mod:`~swarmctl.mission.model`), read and validated from YAML with file and line
(:mod:`~swarmctl.mission.parser`, :mod:`~swarmctl.mission.reader` and the section parsers), flown on a fleet
(:mod:`swarmctl.mission.replay`) and predicted before it flies (:mod:`swarmctl.mission.preflight`).

The names other modules use are re-exported here: the model's (its ``__all__``), the parser's entry points and
the controller bounds. The replay engine and the pre-flight check are imported by their own module paths: they
build on the fleet, which this package does not need to read a mission.
"""

from swarmctl.mission import model
from swarmctl.mission.controller import CONTROLLER_BOUNDS
from swarmctl.mission.model import *
from swarmctl.mission.parser import (
    SHIPPED_MISSIONS_ENV,
    load_mission,
    parse_mission,
    shipped_missions_dir,
    validate_command,
)

__all__ = [
    "CONTROLLER_BOUNDS",
    "SHIPPED_MISSIONS_ENV",
    "load_mission",
    "parse_mission",
    "shipped_missions_dir",
    "validate_command",
]
__all__ += model.__all__
