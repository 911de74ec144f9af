"""Pure formation-control math: numpy and scipy (numba compiles the PX4 model's loop), no I/O, no asyncio, no wall
clock, no global RNG."""
