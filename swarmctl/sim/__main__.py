"""``python -m swarmctl.sim``: the same as ``swarmctl sim``."""

from swarmctl.sim import main

if __name__ == "__main__":  # not again in a part's process (``--processes``)
    raise SystemExit(main())
