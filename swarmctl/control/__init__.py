"""Pure formation-control math: numpy only, no I/O, no asyncio, no wall clock, no global RNG."""
