"""``python -m swarmctl.study.compare``."""

from swarmctl.argv import run_main
from swarmctl.study.compare.command import main

run_main(main, "python -m swarmctl.study.compare")
