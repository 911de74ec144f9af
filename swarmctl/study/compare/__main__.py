"""``python -m swarmctl.study.compare``."""

from swarmctl.study.compare.command import main

raise SystemExit(main())
