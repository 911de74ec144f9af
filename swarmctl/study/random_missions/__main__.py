"""``python -m swarmctl.study.random_missions``."""

from swarmctl.argv import run_main
from swarmctl.study.random_missions.command import main

run_main(main, "python -m swarmctl.study.random_missions")
