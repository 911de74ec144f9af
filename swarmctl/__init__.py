"""swarmctl: fly a swarm of PX4 quadrotors in formation (virtual leader-follower, first-order ADRC, repulsion)."""

__version__ = "0.1.0"
