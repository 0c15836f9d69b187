"""``jspartan falsify`` and its pieces (tiny loops, kinematic physics, CPU).

Compared against: the B-spline's partition of unity and convex hull (offset
bounds), the nominal loop (a zero perturbation changes no bit), a step along the
negative gradient (it lowers the objective), equal evaluation counts of the two
searches, and, for a saved scenario, its own summary replayed through
``jspartan closed-loop --scenario`` bit for bit.
"""

import argparse
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jspartan import cli
from jspartan import falsify as F
from jspartan import loop as LP
from jspartan import perturb as PT
from jspartan import scenario as SC

pytestmark = pytest.mark.xdist_group("falsify")


def test_basis_partition_of_unity_and_bounds():
    """Basis rows are >= 0 and sum to 1, so offsets stay within the knots' bound;
    the projection lands in the normalised space and keeps points already there."""
    b = PT.basis(201)
    assert b.shape == (201, PT.N_KNOTS) and (b >= 0).all()
    np.testing.assert_allclose(b.sum(1), 1.0, atol=1e-6)
    z = PT.sample_unit(jax.random.PRNGKey(0))
    assert float(jnp.linalg.norm(z.ms_knots, axis=-1).max()) <= 1.0 + 1e-6
    big = jax.tree_util.tree_map(lambda x: 5.0 * x + 3.0, z)
    p = PT.project_unit(big)
    assert float(jnp.linalg.norm(p.ms_knots, axis=-1).max()) <= 1.0 + 1e-6
    assert float(jnp.abs(p.conf_knots).max()) <= 1.0
    same = PT.project_unit(z)
    np.testing.assert_allclose(same.ms_knots, z.ms_knots, rtol=1e-6)
    off = b @ np.asarray(PT.from_unit(p).ms_knots)
    assert np.linalg.norm(off, axis=-1).max() <= PT.MS_OFFSET_MAX * (1 + 1e-5)


def test_perturbation_dict_round_trip_and_bounds():
    p = PT.from_unit(PT.sample_unit(jax.random.PRNGKey(1)))
    q = PT.from_dict(json.loads(json.dumps(PT.to_dict(p))))
    np.testing.assert_array_equal(q.ms_knots, p.ms_knots)
    np.testing.assert_array_equal(q.conf_knots, p.conf_knots)
    d = PT.to_dict(p)
    d["conf_knots"][0] = 0.5
    with pytest.raises(ValueError, match="confidence"):
        PT.from_dict(d)


@pytest.fixture(scope="module")
def tiny_loop():
    cfg = LP.tiny_config()
    cfg.episode_s = 9.0
    return LP.ClosedLoop(cfg)


def _scan(cl, key, pert):
    carry, task = cl.reset(key)

    def body(c, index):
        c, out = cl.tick(c, task, perturbation=pert, index=index)
        return c, (out.distance, out.confidence, c.ms_offset, c.gate)

    return cl.rollout(carry, body)[1]


def test_zero_perturbation_is_nominal_and_offset_bounded(tiny_loop):
    """A zero perturbation reproduces the unperturbed loop exactly; the largest one keeps
    the surgeon's offset within 2 cm, off until the surgeon lifts the ring, and moves the
    confidence by at most 0.3."""
    cl = tiny_loop
    key = jax.random.PRNGKey(4)
    nominal = jax.jit(lambda k: cl.episode(k, record=True)[1])(key)
    run = jax.jit(lambda k, p: _scan(cl, k, p))
    d0, c0, o0, _ = run(key, PT.zeros())
    np.testing.assert_array_equal(np.asarray(d0), np.asarray(nominal.distance))
    np.testing.assert_array_equal(np.asarray(c0), np.asarray(nominal.confidence))
    assert float(jnp.abs(o0).max()) == 0.0
    ones = PT.Perturbation(ms_knots=jnp.tile(jnp.array([[0.0, -1.0, 0.0]]), (PT.N_KNOTS, 1)),
                           conf_knots=-jnp.ones(PT.N_KNOTS))  # fmt: skip
    d1, c1, o1, gate = run(key, PT.from_unit(ones))
    n = np.linalg.norm(np.asarray(o1), axis=-1)
    assert n.max() <= PT.MS_OFFSET_MAX + 1e-6 and n.max() > 0.005
    assert float(gate[0]) == 0.0 and float(gate.max()) > 0.0
    assert np.abs(np.asarray(c1) - np.clip(np.asarray(c0) - 0.3, 0, 1)).max() < 1e-6
    assert np.abs(np.asarray(d1) - np.asarray(d0)).max() > 1e-4


@pytest.fixture(scope="module")
def searcher(tiny_loop):
    return F.Searcher(tiny_loop)


def _batch_keys():
    return jnp.stack([jax.random.PRNGKey(4), jax.random.PRNGKey(5)])


def test_gradient_step_lowers_objective(searcher):
    """The gradient through the loop (the searcher's vmapped ``value_and_grad``, the
    program the gradient search runs) is finite and not zero, and a small projected step
    against it lowers the objective J (soft-min distance and the other terms)."""
    z = jax.tree_util.tree_map(
        lambda a, b: 0.3 * jnp.stack([a, b]),
        PT.sample_unit(jax.random.PRNGKey(2)),
        PT.sample_unit(jax.random.PRNGKey(3)),
    )
    (j0, _), g = searcher.value_and_grad(z, _batch_keys(), None)
    for x in jax.tree_util.tree_leaves(g):
        assert np.isfinite(np.asarray(x)).all()
    g0 = jax.tree_util.tree_map(lambda x: x[0], g)
    gn = float(jnp.sqrt(sum(jnp.sum(x * x) for x in jax.tree_util.tree_leaves(g0))))
    assert gn > 0 and float(jnp.abs(g0.ms_knots).max()) > 0
    z1 = PT.project_unit(jax.tree_util.tree_map(lambda a, b: a - 0.02 * b / gn, z, g))
    (j1, _), _ = searcher.value_and_grad(z1, _batch_keys(), None)
    assert float(j1[0]) < float(j0[0])


def test_searches_spend_equal_budgets(searcher):
    """Both searches spend episodes x steps evaluations; the tracked lowest distance
    never rises, and every tracked point lies in the search space."""
    out = {m: searcher.search(m, 2, 2, seed=1, batch=2) for m in ("gradient", "random")}
    for r in out.values():
        assert r["evaluations"] == 4 and len(r["history"]) == 2
        assert r["history"][1] <= r["history"][0]
        assert np.linalg.norm(r["best_z"].ms_knots, axis=-1).max() <= 1 + 1e-5
        assert np.abs(r["best_z"].conf_knots).max() <= 1 + 1e-6
        assert r["nonfinite_grads"] == 0


def test_scenario_replays_bit_exactly(tmp_path, capsys):
    """A scenario saved from falsify's replay function replays through `jspartan
    closed-loop --scenario` with the same summary, bit for bit; an edited expected
    value is reported as a difference with exit status 1."""
    # The regression scenarios' loop (tests/scenarios): its replay program is compiled once.
    loop = dict(perception="oracle", physics="kinematic", episode_s=20.0, adversarial=1.0,
                yield_alpha=0.0)  # fmt: skip
    cl = F.make_loop(loop["perception"], loop["physics"], loop["episode_s"], loop["adversarial"])
    pert = PT.from_unit(PT.sample_unit(jax.random.PRNGKey(3)))
    s, _ = F.replayer(cl)(F.episode_key(5, 2), pert)
    path = str(tmp_path / "s.json")
    SC.write(path, SC.make(5, 2, loop, pert, s, "distance", "test"))
    argv = ["closed-loop", "--scenario", path, "--no-video", "--json", "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["replay_exact"] is True and out["episodes"] == 1
    assert out["min_distance_m"] == SC.summary_values(s)["min_distance_m"]
    assert os.path.isfile(tmp_path / "o" / "fig8.png")
    d = json.load(open(path))
    d["expected"]["min_distance_m"] += 1e-3
    SC.write(path, d)
    assert cli.main([*argv, "--overwrite"]) == 1
    assert "differs in min_distance_m" in capsys.readouterr().err


def test_cli_random_budget_writes_report(tmp_path, capsys):
    """The cheapest real run: two 2 s episodes, one random step each. The JSON holds the
    keys the report promises, the evaluations spent, and every output file is written."""
    out = tmp_path / "f"
    argv = ["falsify", "--episodes", "2", "--steps", "1", "--episode-s", "2", "--budget",
            "random", "--out", str(out), "--json"]  # fmt: skip
    assert cli.main(argv) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for k in ("min_distance_m", "distance_violations", "below_d_s", "velocity_violations",
              "scenarios_saved", "evaluations"):  # fmt: skip
        assert k in res, k
    assert res["evaluations"] == 2 and res["velocity_violations"] == 0
    assert res["random"]["evaluations"] == 2 and "gradient" not in res
    assert res["min_distance_m"] > 0.004  # 2 s: the surgeon is still far away
    for name in ("report.md", "summary.json", "distance.png"):
        assert (out / name).is_file()
    assert (out / "scenarios").is_dir() and not [p for p in os.listdir(out) if p.startswith(".")]
    assert "| closed-loop episode evaluations | 2 | 2 |" in (out / "report.md").read_text()
    assert cli.main(argv) == 2  # the outputs exist now: refused without --overwrite


def _model_loop(sha256, weights="shipped"):
    model = dict(weights=weights, config="saras", image_size=32, seed=0, sha256=sha256)
    return dict(perception="model", physics="kinematic", episode_s=1.0, adversarial=1.0,
                yield_alpha=0.0, model=model)  # fmt: skip


def test_a_model_scenario_replays_only_with_the_weights_it_was_saved_with(tmp_path, capsys):
    """A model-mode scenario records its network (weights, config, frame size, the weights
    file's sha256); replayed against other weights it is refused with exit status 2 and one
    line naming the problem, before any network is built or output written; a model-mode
    loop without its network is not a scenario file."""
    pert = PT.zeros()
    s = {k: np.zeros(()) for k in SC.EXPECTED_KEYS}
    path = str(tmp_path / "m.json")
    SC.write(path, SC.make(0, 0, _model_loop("0" * 64), pert, s, "distance", "test"))
    out = tmp_path / "o"
    argv = ["closed-loop", "--scenario", path, "--no-video", "--out", str(out)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert (
        "saved with other EdSkResNet weights (shipped" in err and len(err.strip().splitlines()) == 1
    )
    assert not out.exists() or not os.listdir(out)
    d = json.load(open(path))
    del d["loop"]["model"]
    SC.write(path, d)
    assert cli.main(argv) == 2
    assert "missing 'model'" in capsys.readouterr().err


def test_falsify_refuses_a_missing_workdir_before_writing(tmp_path, capsys):
    out = tmp_path / "f"
    argv = ["falsify", "--perception", "model", "--workdir", str(tmp_path / "none"),
            "--out", str(out)]  # fmt: skip
    assert cli.main(argv) == 2
    assert "--workdir" in capsys.readouterr().err and not out.exists()


@pytest.mark.long  # minutes of compile: the renderer and EdSkResNet under value_and_grad
def test_model_mode_search_saves_scenarios_that_replay_bit_exactly(tmp_path, capsys):
    """``--perception model`` with random weights at 32x32, two 1 s episodes, one step of
    each search: both budgets spend their evaluations, the gradient through the renderer
    and the network is finite or counted, and a scenario saved from the model-mode replay
    (its network recorded) replays through ``closed-loop --scenario`` bit for bit."""
    from jspartan import loop_cli

    out = tmp_path / "f"
    argv = ["falsify", "--perception", "model", "--random-weights", "--image-size", "32",
            "--episodes", "2", "--steps", "1", "--episode-s", "1", "--batch", "2",
            "--out", str(out), "--json"]  # fmt: skip
    assert cli.main(argv) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["perception"] == "model" and res["evaluations"] == 4
    assert res["gradient"]["evaluations"] == res["random"]["evaluations"] == 2
    assert res["velocity_violations"] == 0
    loop = _model_loop(None, "random")
    ns = argparse.Namespace(
        perception="model", physics="kinematic", adversarial=1.0, yield_alpha=0.0,
        episode_s=1.0, config="saras", workdir="", random_weights=True, image_size=32, seed=0,
    )  # fmt: skip
    cl, variables = loop_cli.build(ns)
    pert = PT.from_unit(PT.sample_unit(jax.random.PRNGKey(3)))
    s, _ = F.replayer(cl, variables)(F.episode_key(0, 1), pert)
    path = str(tmp_path / "m.json")
    SC.write(path, SC.make(0, 1, loop, pert, s, "distance", "test"))
    argv = ["closed-loop", "--scenario", path, "--no-video", "--json", "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["replay_exact"] is True


def test_within_v_bar_surgeons_are_capped_and_fast_ones_are_not():
    """One frame of the perturbed surgeon, lifted and fully gated, pulled toward knots 2 cm
    away with its own speed raised to 0.2 m/s: ``within`` (the default) commands at most
    v_bar; ``fast`` moves the offset at the surgeon's own speed (0.2 m/s, uncapped). The
    bound is the config's (configs/saras.py), also the MPC's v_obstacle."""
    from configs.saras import sim_config
    from sims import saras_operator_modes as SOM

    pert = PT.from_unit(PT.Perturbation(ms_knots=jnp.tile(jnp.array([[1.0, 0.0, 0.0]]),
                                                          (PT.N_KNOTS, 1)),
                                        conf_knots=jnp.zeros(PT.N_KNOTS)))  # fmt: skip
    for surgeon in F.SURGEONS:
        cl = F.make_loop("oracle", episode_s=2.0, surgeon=surgeon)
        assert cl.v_bar == cl.mpc.v_obstacle == sim_config().surgeon_speed_max
        carry, task = cl.reset(jax.random.PRNGKey(0))
        carry = carry.replace(gate=jnp.ones(()), ms=carry.ms.replace(mode=jnp.int32(SOM.MS_LIFT)))
        task = task.replace(user=task.user.replace(speed=jnp.float32(0.2)))
        _, a_ms, off, _ = cl._perturbed_surgeon(carry, task, pert, jax.random.PRNGKey(1), 3)
        speed = float(jnp.linalg.norm(a_ms[:3]))
        if surgeon == "within":
            assert speed <= cl.v_bar * (1 + 1e-5)
        else:
            assert float(jnp.linalg.norm(off)) / cl.frame_dt == pytest.approx(0.2, rel=1e-4)
