"""Pure formation-control math: numpy and scipy (numba compiles the inner loops: the PX4 model's velocity loop,
fhan and fal, the observer's loop model, the pair search), no I/O, no asyncio, no wall clock, no global RNG."""
