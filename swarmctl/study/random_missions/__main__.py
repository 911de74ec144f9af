"""``python -m swarmctl.study.random_missions``."""

from swarmctl.study.random_missions.command import main

raise SystemExit(main())
