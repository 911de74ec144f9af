"""Studies of the flight code: benchmarks (:mod:`.bench`, :mod:`.safety_bench`, :mod:`.view_bench`), the
controller comparison (:mod:`.compare`), the closed-loop experiments (:mod:`.experiments`), the model's fidelity
against PX4 (:mod:`.fidelity`), random missions (:mod:`.random_missions`) and the soak run (:mod:`.soak`).

Nothing in the flight path imports this package.
"""
