"""The fleet: a swarm's lifecycle and its fixed-rate formation loop, over any vehicle backend."""

from swarmctl.fleet.fleet import Fleet, FleetSettings, FormationTarget, VehicleResult, secure_text

__all__ = ["Fleet", "FleetSettings", "FormationTarget", "VehicleResult", "secure_text"]
