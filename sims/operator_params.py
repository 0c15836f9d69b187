"""Constants of the SPARTAN operator's behaviour: heights, tolerances, pace, misses.

Re-exported by :mod:`sims.operators` (read them from there).
"""

CARRY_Z = 0.048  # ring centre height while carrying (clears the pegs)
LIFT_SLACK = 0.007  # the lift ends this far below CARRY_Z (ring centre 1 cm above a peg top)
# The receiver closes on a ring that the giver's tremor keeps moving: chasing it to within
# TOL_FINE took up to 7 s; the env grasps within 3.5 mm (``grasp_tol``).
TOL_RECV = 0.0024
# The receiver waits this far outside the rim for the giver (then closes in: recv_in).
RECV_STANDOFF = 0.015
NEAR_SPEED = 0.85  # speed close to a goal, fraction of the user's speed (far: faster, _move)
# Slowest approach at a goal, fraction of that speed (the SARAS operators: 0.25). The tremor
# (AR(1), up to 2.5 mm/s) is as fast as a 0.25 approach of a slow user: homing in on a 1.6 mm
# tolerance became a random chase (descend p95 3.9 s against 1.8 s without tremor for
# user 2 of seed 0, simulated); at 0.4 the pull dominates (2.5 s).
NEAR_FLOOR = 0.4
# Own reach and carry moves, fraction of the hand's speed: the long free-space moves, sped up
# so that one hand at a time still completes the task in about six minutes while the
# shortest actions (releases, missed grasps) keep their length.
TRANSPORT_SPEED = 1.0
# SPARTAN-only pace (``sims.users`` is shared with the SARAS task): reaction delays are this
# times the user's; with NEAR_SPEED it sets the default episodes to about 5-6 minutes.
REACT_SCALE = 1.0
REACT_SHAPE = 4.0  # gamma shape of reaction delays (exponential = 1: too long a tail)
WAIT_MAX_S = 2.0  # longest single pause (a reaction delay or a hesitation)
CHAIN_REACT = 0.3  # delay between sub-movements of one action, fraction of a reaction time
# The giver lets go this long after it would react to the receiver's closing: it feels the
# receiver take the ring first. Receiver grasps of quick users took under 1.5 s without it
# (7 of the 34 segments under 1.5 s in a 4-episode run).
HANDOFF_S = 0.5
# SPARTAN-only spread of pace (``sims.users.compress_pace``): each user's speed and reaction
# time keep this fraction of their log-distance from the population's midpoint. With the
# full spread the slowest users' actions ran past 6 s (user 2 of seed 0: 18 of the 27
# segments over 6 s in 4 episodes) while the quickest finished in under 4 minutes.
PACE_SPREAD = 0.85
# A hand that missed its grasp opens and backs off this far up before trying again (a
# receiver, whose ring the giver still holds: less); the shortest labelled actions were
# these (50 of 78 under 1.8 s with 2 cm and 1 cm).
MISS_UP, MISS_UP_RECV = 0.03, 0.015
RETREAT_UP = 0.02  # the withdrawal after a release rises this far
# SPARTAN-only scale of each user's ``grasp_fail`` (``sims.users`` is shared with the SARAS
# task): with one hand at a time every miss lengthens the episode.
GRASP_FAIL_SCALE = 0.6
# Tremor of a hand resting idle, fraction of the user's (it rests, not holding a pose).
REST_TREMOR = 0.3
# Misaimed releases (``UserParams.place_miss``, ``place_err``): at most this many in a row
# for one ring (then the hand takes more care and the release is aimed right).
PLACE_MISS_MAX = 2
# The lateral error of a misaimed release lies mostly along the view (depth, y): its x part
# is shrunk by this factor before the error is scaled to its size.
PLACE_DEPTH_X = 0.6
