"""Regression scenarios: worst cases found by ``jspartan falsify``, replayed with invariants.

Each file in ``tests/scenarios/`` is an episode (seed, loop settings, bounded
perturbation) that came within d_s of the surgeon's instrument. Replayed, every
tick must keep the controller's own guarantees:

* |u_xyz| <= alpha * u_max (+1e-6) at every tick;
* the MPC flags FLAG_UNSAFE_START (and calls infeasible) every tick that starts
  below d_s of the surgeon's capsule, and only ticks it flags are infeasible;
* on a feasible tick, the distance it promises against the surgeon's current and
  predicted capsules (``next_distance``) is >= d_s;
* a tick that starts feasible and ends below d_s ends below that promise: the
  surgeon moved otherwise than predicted (the cause of every such finding).

The saved minimum distance is reproduced to 1e-5 m (bit for bit on the machine
that saved it; ``tests/test_falsify.py`` checks the bitwise replay).
"""

import glob
import json
import os

import numpy as np
import pytest

import mpc
from jspartan import falsify as F
from jspartan import scenario as SC

pytestmark = pytest.mark.xdist_group("falsify")

FILES = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "scenarios", "*.json")))


@pytest.fixture(scope="module")
def replayers():
    cache = {}

    def get(loop: dict):
        key = json.dumps(loop, sort_keys=True)
        if key not in cache:
            cl = F.make_loop(loop["perception"], loop["physics"], loop["episode_s"],
                             loop["adversarial"], loop["yield_alpha"])  # fmt: skip
            cache[key] = (cl, F.replayer(cl))
        return cache[key]

    return get


def test_there_are_scenarios():
    assert len(FILES) >= 2


@pytest.mark.parametrize("path", FILES, ids=os.path.basename)
def test_scenario_invariants(path, replayers):
    sc, pert = SC.read(path)
    cl, replay = replayers(sc["loop"])
    s, tr = replay(F.episode_key(sc["seed"], sc["episode"]), pert)
    d_s = cl.mpc.d_s
    speed = np.linalg.norm(tr.u[:, :3], axis=-1)
    assert (speed <= tr.alpha * cl.mpc.u_max + 1e-6).all()
    assert int(s["velocity_violations"]) == 0
    start = tr.distance[:-1]  # distance to the surgeon's capsule at the start of ticks 1..
    unsafe_start = (tr.flag[1:] & mpc.FLAG_UNSAFE_START) > 0
    assert unsafe_start[start < d_s].all() and not tr.feasible[1:][start < d_s].any()
    np.testing.assert_array_equal(unsafe_start, ~tr.feasible[1:])
    assert (tr.next_distance[tr.feasible] >= d_s - 1e-7).all()
    broke = tr.feasible & (tr.distance < d_s)
    assert (tr.distance[broke] < tr.next_distance[broke]).all()
    assert abs(float(s["min_distance_m"]) - sc["expected"]["min_distance_m"]) < 1e-5
    if sc["finding"] == "distance":
        assert broke.any() and float(s["min_distance_m"]) < d_s
    if sc["finding"] == "below_d_s":
        assert float(s["min_distance_m"]) < d_s


def test_a_task_that_moved_on_within_m_tol_of_the_end_is_not_a_wrong_state(replayers):
    """``oracle_random_state_0000``: the task moved to A05 0.2 s before the end while the
    (offset) confidence was below T_h, so the automaton was still in GoToRing at the last
    tick: its designed wait of up to M_tol before UserInput, cut by the episode's end.
    ``wrong_final_state`` asks the mismatch to last the M_tol + 1 final ticks, so this
    episode is not counted, although its last tick alone mismatches."""
    from jspartan import supervisor as SV

    sc, pert = SC.read(os.path.join(os.path.dirname(__file__), "scenarios",
                                    "oracle_random_state_0000.json"))  # fmt: skip
    cl, replay = replayers(sc["loop"])
    s, tr = replay(F.episode_key(sc["seed"], sc["episode"]), pert)
    want = SV.STATE_OF_ACTION[tr.true_action]
    astray = ~SV.is_stopped(tr.mode) & (tr.mode != want)
    assert astray[-1] and not astray[-(cl.sup.m_tol_ticks + 1) :].all()
    assert not bool(s["wrong_final_state"])
