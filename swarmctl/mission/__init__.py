"""Missions: the typed mission (:mod:`~swarmctl.mission.model`), read and validated from YAML with file and line
(:mod:`~swarmctl.mission.parser`, :mod:`~swarmctl.mission.reader` and the section parsers), flown on a fleet
(:mod:`swarmctl.mission.replay`) and predicted before it flies (:mod:`swarmctl.mission.preflight`).

The names other modules use are re-exported here. The replay engine and the pre-flight check are imported by
their own module paths: they build on the fleet, which this package does not need to read a mission.
"""

from swarmctl.mission.controller import CONTROLLER_BOUNDS
from swarmctl.mission.model import (
    AVOIDANCE_MODES,
    DEFAULT_SPACING_M,
    FAULT_KINDS,
    MAX_ALTITUDE_M,
    MAX_DISTANCE_M,
    MAX_DURATION_S,
    MAX_FILE_BYTES,
    MAX_SPACING_M,
    MAX_SPEED_MPS,
    MAX_VEHICLES,
    PLANNED_SPACING_MARGIN_M,
    PX4_LAND_SPEED_MPS,
    PX4_TAKEOFF_SPEED_MPS,
    SPAWN_LAYOUTS,
    AltitudeStep,
    FaultSpec,
    FormationStep,
    GeoOrigin,
    HoldStep,
    LandStep,
    Mission,
    MoveStep,
    Step,
    TakeoffStep,
    default_timeouts,
    planned_spacing_error,
)
from swarmctl.mission.parser import (
    SHIPPED_MISSIONS_ENV,
    load_mission,
    parse_mission,
    shipped_missions_dir,
    validate_command,
)

__all__ = [
    "AVOIDANCE_MODES",
    "CONTROLLER_BOUNDS",
    "DEFAULT_SPACING_M",
    "FAULT_KINDS",
    "MAX_ALTITUDE_M",
    "MAX_DISTANCE_M",
    "MAX_DURATION_S",
    "MAX_FILE_BYTES",
    "MAX_SPACING_M",
    "MAX_SPEED_MPS",
    "MAX_VEHICLES",
    "PLANNED_SPACING_MARGIN_M",
    "PX4_LAND_SPEED_MPS",
    "PX4_TAKEOFF_SPEED_MPS",
    "SHIPPED_MISSIONS_ENV",
    "SPAWN_LAYOUTS",
    "AltitudeStep",
    "FaultSpec",
    "FormationStep",
    "GeoOrigin",
    "HoldStep",
    "LandStep",
    "Mission",
    "MoveStep",
    "Step",
    "TakeoffStep",
    "default_timeouts",
    "load_mission",
    "parse_mission",
    "planned_spacing_error",
    "shipped_missions_dir",
    "validate_command",
]
