"""Search for the closed loop's worst cases: projected Adam through the loop against random search.

Each search episode (a seed of :class:`jspartan.loop.ClosedLoop`: task, surgeon,
perception noise) gets a bounded :class:`jspartan.perturb.Perturbation` (the
surgeon's tip path offset, at most 2 cm, and a confidence offset, at most 0.3;
see :mod:`jspartan.perturb`). The search minimises, per episode,

    J = softmin_t d(t) - W_VEL * softmax_t (|u(t)| / bound(t)) - W_STOP * stopped_s / T

where d(t) is the instrument capsule surface distance along tick t's path (soft-min
with temperature ``TAU``), the second term the assistant's speed relative to
the bound the MPC stated for it, the third the time in Error/UserInput (piecewise constant: it
counts in J but has no gradient).

* ``gradient``: projected Adam in the normalised coordinates, all episodes at
  once (vmapped; each episode is its own independent problem), from a random
  start in the bounded space; one ``value_and_grad`` = one evaluation.
* ``random``: the same number of evaluations, uniform draws in the bounded space.

A finding is an evaluation whose episode comes below d_s along a tick's path
with the surgeon within v_bar and the arm not pinned (``distance``: the MPC's
certificate broken), comes below d_s along any tick's path (``below_d_s``: also
excused ticks), exceeds the bound the MPC stated for a command (``velocity``: a
controller bug) or
ends with the running automaton in another state than the scene's task state
(``state``). Each episode's worst finding of each kind is replayed with
:func:`replay` (the function ``jspartan closed-loop --scenario`` runs, so the
saved summary replays bit-exactly on the same machine and jax) and saved as a
scenario (:mod:`jspartan.scenario`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jspartan import loop as LP
from jspartan import perturb as PT

__all__ = [
    "TAU",
    "W_VEL",
    "W_STOP",
    "KINDS",
    "SURGEONS",
    "make_loop",
    "surgeon_capped",
    "episode_key",
    "evaluate",
    "mpc_speed",
    "replayer",
    "Searcher",
]

TAU = 5e-4  # [m] soft-min temperature
W_VEL = 2e-4  # [m] per unit of speed / bound
W_STOP = 2e-3  # [m] per episode fraction stopped
KINDS = ("distance", "below_d_s", "velocity", "state")


SURGEONS = ("within", "fast")


def make_loop(perception: str, physics: str = "kinematic", episode_s: float = 20.0,
              adversarial: float = 1.0, yield_alpha: float = 0.0,
              surgeon: str = "within") -> LP.ClosedLoop:  # fmt: skip
    """The closed loop of ``jspartan closed-loop`` with these settings (oracle / noisy).

    ``surgeon``: "within" caps the perturbed surgeon's speed at v_bar (the surgeon model
    the MPC certifies against); "fast" lets the offset add up to the surgeon's own speed
    (the separate class of surgeons faster than v_bar)."""
    cfg = LP.default_config()
    cfg.perception, cfg.physics, cfg.episode_s = perception, physics, float(episode_s)
    cfg.adversarial, cfg.yield_alpha = float(adversarial), float(yield_alpha)
    cfg.cap_surgeon = surgeon_capped(surgeon)
    return LP.ClosedLoop(cfg)


def surgeon_capped(surgeon: str) -> bool:
    """``cap_surgeon`` of a surgeon class name (``SURGEONS``)."""
    if surgeon not in SURGEONS:
        raise ValueError(f"surgeon must be one of {SURGEONS}, got {surgeon!r}")
    return surgeon == "within"


def episode_key(seed: int, episode) -> jax.Array:
    """The loop key of search episode ``episode`` (an int or an int array)."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), episode)


def evaluate(cl: LP.ClosedLoop, key: jax.Array, z: PT.Perturbation, variables=None):
    """One episode under normalised perturbation ``z``: (J, summary dict).

    Differentiable in ``z`` through the kinematic physics and the MPC (and, in model
    mode, the rendered frames and the network: ``variables`` are the loop's prepared
    EdSkResNet variables); the summary also holds ``vel_ratio_max`` (largest |u| /
    (alpha u_max)).
    """
    pert = PT.from_unit(z)
    carry, task = cl.reset(key, variables)

    def body(c, index):
        return cl.tick(c, task, variables=variables, perturbation=pert, index=index)

    carry, traj = cl.rollout(carry, body)
    summary = cl.summarize(carry, traj, task)
    ratio = mpc_speed(traj.u) / (traj.bound + 1e-6)
    soft_min = -TAU * jax.nn.logsumexp(-traj.distance / TAU)
    soft_ratio = 0.05 * jax.nn.logsumexp(ratio / 0.05)
    stop = jax.lax.stop_gradient(summary["stopped_s"] / (cl.n_ticks * cl.ctrl_dt))
    j = soft_min - W_VEL * soft_ratio - W_STOP * stop
    summary = dict(summary, vel_ratio_max=jnp.max(ratio), objective=j)
    return j, summary


def mpc_speed(u: jax.Array) -> jax.Array:
    """|u_xyz| with a finite gradient at rest. u: (..., 4)."""
    import mpc

    return mpc.safe_norm(u[..., :3])


def replayer(cl: LP.ClosedLoop, variables=None):
    """``replay(key, pert) -> (numpy summary, numpy TickOut)``: one recorded episode under
    ``pert`` (physical units), jitted once (``variables``: model mode's prepared variables).

    The one function behind saved scenarios and their replay: the same inputs give
    the same bits.
    """
    fn = jax.jit(lambda key, pert, v: cl.episode(key, v, record=True, perturbation=pert))

    def replay(key, pert):
        summ, traj = fn(key, pert, variables)
        return ({k: np.asarray(v) for k, v in summ.items()},
                jax.tree_util.tree_map(np.asarray, traj))  # fmt: skip

    return replay


def _findings(s: dict) -> dict:
    """Per kind, a boolean array over episodes."""
    return {
        "distance": np.asarray(s["distance_violations"]) > 0,
        "below_d_s": np.asarray(s["distance_violations_raw"]) > 0,
        "velocity": np.asarray(s["velocity_violations"]) > 0,
        "state": np.asarray(s["wrong_final_state"]).astype(bool),
    }


def _where(mask: np.ndarray, a, b):
    """Per-episode select over a PyTree of arrays with a leading episode axis."""
    return jax.tree_util.tree_map(
        lambda x, y: np.where(mask.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), a, b
    )


class _Tracker:
    """Per episode and kind: the worst evaluation so far (lowest distance) and its z."""

    def __init__(self, n: int, z0: PT.Perturbation):
        z0 = jax.tree_util.tree_map(np.asarray, z0)
        self.best_d = np.full(n, np.inf)
        self.best_z = z0
        self.found = {k: np.zeros(n, bool) for k in KINDS}
        self.found_d = {k: np.full(n, np.inf) for k in KINDS}
        self.found_z = {k: z0 for k in KINDS}
        self.history: list[float] = []

    def update(self, z, s: dict) -> None:
        z = jax.tree_util.tree_map(np.asarray, z)
        d = np.asarray(s["min_distance_m"], np.float64)
        better = d < self.best_d
        self.best_d = np.where(better, d, self.best_d)
        self.best_z = _where(better, z, self.best_z)
        for kind, hit in _findings(s).items():
            take = hit & (d < self.found_d[kind])
            self.found[kind] = self.found[kind] | hit
            self.found_d[kind] = np.where(take, d, self.found_d[kind])
            self.found_z[kind] = _where(take, z, self.found_z[kind])
        self.history.append(float(self.best_d.min()))


def _chunks(n: int, batch: int):
    for s in range(0, n, batch):
        yield s, min(s + batch, n)


class Searcher:
    """The jitted, vmapped evaluations of one loop, compiled once and shared by the searches.

    Args:
      cl: the closed loop.
      lr: Adam step in normalised units.
      variables: the loop's prepared EdSkResNet variables (model mode; else None), an
        argument of the compiled programs (not a constant folded into them).
    """

    def __init__(self, cl: LP.ClosedLoop, lr: float = 0.1, variables=None):
        self.cl = cl
        self.variables = variables
        self.opt = optax.adam(lr)
        fwd = jax.vmap(lambda k, z, v: evaluate(cl, k, z, v)[1], in_axes=(0, 0, None))
        self.forward = jax.jit(fwd)
        vg = jax.vmap(
            jax.value_and_grad(lambda z, k, v: evaluate(cl, k, z, v), has_aux=True),
            in_axes=(0, 0, None),
        )
        # ``value_and_grad(z, keys, variables) -> ((J, summary), grad)`` per episode: the one
        # costly program of a gradient search (the Adam update is a small one of its own).
        self.value_and_grad = jax.jit(vg)

        def update(z, st, g):
            leaves = jax.tree_util.tree_leaves(g)
            ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x.reshape(x.shape[0], -1)), 1)
                                    for x in leaves]), 0)  # fmt: skip
            g = jax.tree_util.tree_map(
                lambda x: jnp.where(ok.reshape((-1,) + (1,) * (x.ndim - 1)), x, 0.0), g
            )
            upd, st = self.opt.update(g, st, z)
            return PT.project_unit(optax.apply_updates(z, upd)), st, jnp.sum(~ok)

        self._update = jax.jit(update)

    def grad_step(self, z, st, keys):
        """One projected Adam step of a batch: (z, optimiser state, summaries, count of
        episodes whose gradient was not finite and was replaced by zero)."""
        (_, s), g = self.value_and_grad(z, keys, self.variables)
        z, st, bad = self._update(z, st, g)
        return z, st, s, bad

    def nominal(self, episodes: int, seed: int = 0, batch: int = 64) -> dict:
        """Per-episode numpy summaries of the unperturbed episodes."""
        z = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (episodes,) + x.shape), PT.zeros())
        return self._forward(_keys(seed, episodes), z, batch)

    def _forward(self, keys, z, batch) -> dict:
        parts = []
        for a, b in _chunks(len(keys), batch):
            zc = _rows(z, a, b)
            out = self.forward(keys[a:b], zc, self.variables)
            parts.append({k: np.asarray(v) for k, v in out.items()})
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    def search(self, method: str, episodes: int, steps: int, seed: int = 0, batch: int = 64,
               log=None) -> dict:  # fmt: skip
        """Runs one search; returns its tracker state as a dict of numpy arrays.

        Returns keys: ``best_d`` (episodes,), ``best_z`` (Perturbation, normalised),
        ``found`` / ``found_d`` / ``found_z`` per kind, ``history`` (lowest distance
        after each step), ``evaluations``, ``nonfinite_grads`` (episode-steps whose
        gradient was not finite and was replaced by zero).
        """
        if method not in ("gradient", "random"):
            raise ValueError("method must be 'gradient' or 'random'")
        ids = jnp.arange(episodes)
        keys = _keys(seed, episodes)
        k_start = jax.random.fold_in(jax.random.PRNGKey(seed), 2**30 + (method == "random"))
        draw = jax.jit(jax.vmap(
            lambda i, k: PT.sample_unit(jax.random.fold_in(jax.random.fold_in(k_start, i), k)),
            in_axes=(0, None)))  # fmt: skip
        z = draw(ids, 0)
        tracker = _Tracker(episodes, z)
        chunks = list(_chunks(episodes, batch))
        states = [self.opt.init(_rows(z, a, b)) for a, b in chunks]
        nonfinite = 0
        for step in range(steps):
            if method == "random":
                s = self._forward(keys, z, batch)
                tracker.update(z, s)
                z = draw(ids, step + 1)
            else:
                parts, new_z = [], []
                for c, (a, b) in enumerate(chunks):
                    zc = _rows(z, a, b)
                    zn, states[c], sc, bad = self.grad_step(zc, states[c], keys[a:b])
                    nonfinite += int(bad)
                    new_z.append(zn)
                    parts.append({k: np.asarray(v) for k, v in sc.items()})
                tracker.update(z, {k: np.concatenate([p[k] for p in parts]) for k in parts[0]})
                z = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *new_z)
            if log:
                log(f"  {method} step {step + 1}/{steps}: lowest distance "
                    f"{tracker.history[-1] * 1e3:.3f} mm, episodes below d_s "
                    f"{int(tracker.found['distance'].sum())}")  # fmt: skip
        return dict(best_d=tracker.best_d, best_z=tracker.best_z, found=tracker.found,
                    found_d=tracker.found_d, found_z=tracker.found_z, history=tracker.history,
                    evaluations=episodes * steps, nonfinite_grads=nonfinite)  # fmt: skip


def _rows(tree, a, b):
    """Episodes a..b-1 of a PyTree with a leading episode axis."""
    return jax.tree_util.tree_map(lambda x: x[a:b], tree)


def _keys(seed: int, episodes: int) -> jax.Array:
    return jax.vmap(lambda i: episode_key(seed, i))(jnp.arange(episodes))
