"""The vehicle backends behind one interface (:mod:`swarmctl.vehicles.base`): the built-in mock swarm
(:mod:`swarmctl.vehicles.mock`) and PX4 through MAVSDK (:mod:`swarmctl.vehicles.mavsdk`). Import the backend
module you use; this package imports none of them (MAVSDK is heavy)."""
