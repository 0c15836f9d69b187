"""Regression scenarios: worst cases found by ``jspartan falsify``, replayed with invariants.

Each file in ``tests/scenarios/`` is an episode (seed, loop settings, bounded
perturbation) that a search drove within d_s of the surgeon's instrument (under the
controller of its ``found_by`` run; the earliest ones under the 10 Hz controller
without the surgeon model). Replayed, every tick must keep the controller's own
guarantees, compared against the replayed trajectory:

* |u_xyz| <= the bound the MPC stated for that command (alpha * u_max, or v_evade
  when evading) at every tick, and that bound is the state's own;
* no tick's path comes below d_s unless it is excused (the surgeon above v_bar or
  the arm pinned): ``distance_violations`` is 0;
* on a certified tick the MPC's lower bound (``next_distance``) is >= d_s, and the
  distance measured along the path is >= that bound unless the surgeon broke its model.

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
                             loop["adversarial"], loop["yield_alpha"],
                             loop.get("surgeon", "within"))  # fmt: skip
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
    evading = (tr.flag & mpc.FLAG_EVADING) > 0
    np.testing.assert_allclose(tr.bound[~evading], (tr.alpha * cl.mpc.u_max)[~evading])
    assert (speed <= tr.bound + 1e-6).all() and int(s["velocity_violations"]) == 0
    assert int(s["distance_violations"]) == 0
    cert = tr.feasible
    assert (tr.next_distance[cert] >= d_s).all()
    kept = cert & ~tr.fast
    assert (tr.distance[kept] >= tr.next_distance[kept] - 1e-6).all()
    assert abs(float(s["min_distance_m"]) - sc["expected"]["min_distance_m"]) < 1e-5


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
