"""``python -m swarmctl.sim``: the same as ``swarmctl sim``."""

from swarmctl.sim import main

raise SystemExit(main())
