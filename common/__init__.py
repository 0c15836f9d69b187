"""The lowest layer, shared by every package: the bad-input error (:mod:`common.errors`),
the argument shape checks (:mod:`common.shapes`) and the platform rules of the configs
(:mod:`common.platforms`). It imports nothing of the project's other packages, so the
simulator (``sims``) and the MPC (``mpc``) stand alone on it."""
