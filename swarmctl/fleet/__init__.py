"""The fleet: a swarm's lifecycle, its fixed-rate formation loop, and its recovery, over any vehicle backend.

- :mod:`.target`: :class:`FormationTarget`, where the swarm should be (immutable; the fleet replaces it).
- :mod:`.fleet`: :class:`Fleet`, the lifecycle (connect, arm, take off, offboard, secure, land).
- :mod:`.loop`: the fixed-rate tick (telemetry snapshot -> control law -> setpoints), the senders, the monitor.
- :mod:`.recovery`: lost vehicles, rejoins, the geofence, and the slots reassigned after them.
- :mod:`.avoidance`: planned transitions and the safety layer's fit to the formation.
- :mod:`.commands` and :mod:`.plural`: one command to many vehicles, and how that is told.
- :mod:`.state`, :mod:`.status`, :mod:`.supervisor`: what the parts share, what the fleet shows, and the owner
  of background tasks.
"""

from swarmctl.fleet.fleet import Fleet
from swarmctl.fleet.plural import VehicleResult, names_text, secure_text
from swarmctl.fleet.state import FleetSettings
from swarmctl.fleet.supervisor import BackgroundTasks
from swarmctl.fleet.target import FormationTarget

__all__ = ["BackgroundTasks", "Fleet", "FleetSettings", "FormationTarget", "VehicleResult", "names_text", "secure_text"]
