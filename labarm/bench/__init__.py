"""The benchmarks against the anchor libraries: their one home.

``labarm bench NAME`` runs one (kinematics, ik, plan, vision, sim, demo, soak), ``labarm bench
all`` (``make bench``) runs kinematics, ik, plan, vision and sim each in its own process and
prints one table of ratios against the anchors (:mod:`labarm.bench.run_all`). Every module
here exposes ``add_arguments(parser)`` and ``run(args) -> int``; anchor libraries (pinocchio,
TRAC-IK, OMPL) are imported inside the functions that use them, so a benchmark without its
anchor still runs and says what is missing. Nothing here is a timed assertion of the tests.
"""
