"""Rollouts of both tasks' scripted operators against checksums recorded from the operators
as they were before they were rewritten as transition tables.

Per rollout every output array (labels, modes, phases, tips, grips, held rings, ring poses)
is hashed (sha256 of dtype, shape and bytes) and compared with the recorded digest, so a
change anywhere in the state machines, their draws or their motion law shows. The digests
hold for this jax/jaxlib/mujoco and CPU; XLA may fuse a rewritten program differently and
change a float in its last bit: then the integer arrays (labels, modes, phases, held) must
still match exactly and the floats to ``FLOAT_ATOL`` of the recorded sums (``_summary``).

Rollouts (CPU; MuJoCo C physics where the task has it, so the default test is quick):

* ``spartan_bimanual_mjc``: SPARTAN, two episodes of the ``tiny`` config for 25 s with
  ``sim.bimanual=1`` (handovers, relays, both hands at once) on the MuJoCo C path
  (:func:`sims.spartan_task.make_chunk_runner`);
* ``spartan_novice_mjc``: the same two episodes with the config's own settings and the
  novice habits three times as likely (``sim.novice=3``: regrasps, broken-off and turned
  reaches, turned carries, misplaced rings, looks around), pinned when they were added;
* ``saras_mjc``: SARAS, two recordings (the second adversarial) for 20 s, the operators
  driven through the env's MuJoCo C tick (:meth:`sims.env.PegRingEnv.tick_writes`), as
  :func:`sims.spartan_task.make_mjc_chunk_runner` does for SPARTAN;
* long (``pytest -m long tests``, not in the default run): ``spartan_mjc`` (three episodes of the default operator, 40 s),
  ``spartan_long_mjc`` (two whole bimanual episodes, up to 150 s),
  ``saras_long_mjc`` (40 s), and on MJX ``spartan_mjx`` (2.5 s of
  :func:`sims.rollout.rollout`) and ``saras_mjx`` (4 s of two adversarial recordings,
  :func:`sims.saras_task.make_chunk_runner`).

The default test's cost is the XLA compile of the vmapped operators; with the suite's
persistent compilation cache warm both rollouts take about 16 s of CPU time.

Run ``python -m tests.test_operator_checksums [NAME ...]`` to print the digests of the current code.
"""

from __future__ import annotations

import hashlib
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jspartan.config import load_config

FLOAT_ATOL = 1e-4

# Recorded before the rewrite (see the module docstring); the SARAS entries re-recorded
# when the SARAS operators gained their human variability (minimum-jerk motion, waypoint
# offsets, idle drift, jaw rest openings, sensor readings; docs/SIMULATOR.md);
# ``spartan_novice_mjc`` when the novice habits were added (commit 9e063bb's operator).
DIGESTS: dict[str, dict[str, str]] = {
    "saras_long_mjc": {
        "action": "35aaf026fb3aa885",
        "grip": "5d7f0aa82a65ea89",
        "held": "1622390c9e9c0d3c",
        "mode": "fef753fe90dd6a28",
        "ring_pos": "46d8fc6c13179fdf",
        "ring_quat": "a8a9dc053daeaa4a",
        "tip": "31e23f280efdf5d0",
    },
    "saras_mjc": {
        "action": "1293d06fa5a3a114",
        "grip": "47263174c31890ea",
        "held": "16e83b86c7aaf642",
        "mode": "7d441dda98417278",
        "ring_pos": "15f8ae3af173fbd7",
        "ring_quat": "7d446bded382ed7d",
        "tip": "042245901fe2aa26",
    },
    "saras_mjx": {
        "action": "93a70d986cb5126b",
        "colour": "6ba049c298f5563f",
        "end": "2cdecb659a9925a5",
        "grip": "d848111d977932b1",
        "grip_meas": "c56b9a6830c67090",
        "held": "490ffccc4e0a558c",
        "mode": "2ca024f14037a1d3",
        "orient": "3e8a617377519824",
        "phase": "ddcc79bdf23361c4",
        "render_seed": "17db26683c1fc2d6",
        "ring": "6ba049c298f5563f",
        "ring_pos": "6331d31483172e39",
        "ring_quat": "59337d0eff298398",
        "tip": "83e63e80ae4201a7",
        "tip_meas": "c899dfd8ce5ea0cc",
        "tip_vel": "fec43173a472e5f3",
    },
    "spartan_bimanual_mjc": {
        "end": "b28cd29bf4cb2e4d",
        "grip": "1be04ec118d8b5a5",
        "held": "797ad9e8477377e9",
        "mode": "fbf5aecce1bc3787",
        "phase": "f63781399a185ad1",
        "ring_pos": "6b812a6c4cb1e7d0",
        "ring_quat": "aac18634aa6d1a45",
        "target": "74af4fa7c330788f",
        "tip": "2bbab1daad0e5639",
        "tip_vel": "2b0266a3f4295aa4",
        "verb": "5f390dc93aa7570c",
    },
    "spartan_novice_mjc": {
        "end": "b28cd29bf4cb2e4d",
        "grip": "11d4f4952f1ea880",
        "held": "b723d0e71038ad62",
        "mode": "78d498284fb4feb5",
        "phase": "d6a0d1153e3f5fbf",
        "ring_pos": "f662ab4c94532e65",
        "ring_quat": "bd46b321520d5682",
        "target": "d398b3c8b370ac5f",
        "tip": "ebd92bdb33fff681",
        "tip_vel": "d6c330d84eea75b3",
        "verb": "701e13dda3a42d82",
    },
    "spartan_long_mjc": {
        "end": "588ad1e931d0703a",
        "grip": "2ddb71c9eee620c7",
        "held": "866244fe6d1b5b32",
        "mode": "1aabe12bac1e11ea",
        "phase": "feba57b9ab048f07",
        "ring_pos": "9fe438de9b60f06a",
        "ring_quat": "f959845cb3c228e8",
        "target": "af7ff762aec82e95",
        "tip": "8871719c5396f3dd",
        "tip_vel": "993b60311d14e143",
        "verb": "f7c987ddb0f3d1fe",
    },
    "spartan_mjc": {
        "end": "c0ab0ac43af348cd",
        "grip": "6a65119bf70278b5",
        "held": "efbb1ada6f9923ba",
        "mode": "a809b880956c7292",
        "phase": "bcae99d8c2c54c04",
        "ring_pos": "bcfb6bdcd3027599",
        "ring_quat": "7640edb69c104746",
        "target": "a8d46ee8dda58a07",
        "tip": "2ad596b578e8cd88",
        "tip_vel": "ef1ab62853f45c74",
        "verb": "e663f2668d63e8c1",
    },
    "spartan_mjx": {
        "end": "596893b1ab96b892",
        "grip": "ca705c1ff601a8e1",
        "held": "a011cc5467d08946",
        "mode": "fe26c4b8fdb6a44f",
        "phase": "64d6a3eca025a1dd",
        "ring_pos": "e4da540c1efe560b",
        "ring_quat": "6259b6a529fb5693",
        "target": "17d8a0da8881a71e",
        "tip": "968360863580164c",
        "tip_vel": "7a96526d9bf861f6",
        "verb": "2950a46c8e906ed1",
    },
}
SUMMARIES: dict[str, dict[str, list[float]]] = {
    "saras_long_mjc": {
        "grip": [958.7586943954229, 958.7586943954229],
        "ring_pos": [1015.8248928170651, 1366.9215362230316],
        "ring_quat": [2501.0235132046623, 3291.191180230227],
        "tip": [-126.36707579258291, 1494.4850235582671],
    },
    "saras_mjc": {
        "grip": [400.5678569227457, 400.5678569227457],
        "ring_pos": [500.4351896138396, 685.2416184179019],
        "ring_quat": [1250.5117566710335, 1645.595589999579],
        "tip": [-161.70472410560978, 619.6944671884521],
    },
    "saras_mjx": {
        "grip": [109.97781172394753, 109.97781172394753],
        "grip_meas": [100.03971351310611, 100.03971351310611],
        "ring_pos": [95.40001083118841, 137.0447374987416],
        "ring_quat": [244.66182300672637, 335.32421171245613],
        "tip": [-58.08483356749639, 80.78399160923436],
        "tip_meas": [-57.72596404206706, 80.6014554448775],
        "tip_vel": [-18.2285549484659, 22.89396428084001],
    },
    "spartan_bimanual_mjc": {
        "grip": [710.5000048279762, 710.5000048279762],
        "ring_pos": [-46.68853481070799, 108.88496378388867],
        "ring_quat": [1219.3421046489457, 2537.8743972210978],
        "tip": [103.94682416145224, 1166.8476452546893],
        "tip_vel": [3.1278944339320205, 116.25929446907926],
    },
    "spartan_novice_mjc": {
        "grip": [726.0000059753656, 726.0000059753656],
        "ring_pos": [-41.84976177714586, 115.00517622108191],
        "ring_quat": [1280.380391971979, 2444.7692625198642],
        "tip": [105.26368977432139, 1033.232475651137],
        "tip_vel": [3.3717291673786747, 130.6673243723951],
    },
    "spartan_long_mjc": {
        "grip": [3472.0000167042017, 3472.0000167042017],
        "ring_pos": [48.822816194621964, 674.9374163067032],
        "ring_quat": [5999.2661863483145, 12335.35228395136],
        "tip": [157.3011559452989, 6017.831012073884],
        "tip_vel": [6.230164469387979, 343.18975892194067],
    },
    "spartan_mjc": {
        "grip": [1732.500008791685, 1732.500008791685],
        "ring_pos": [-100.85387218872718, 289.58383182439],
        "ring_quat": [2432.9911058896655, 6309.103410422191],
        "tip": [-348.3539121190315, 2272.0151047236777],
        "tip_vel": [-1.1246349178148591, 213.4099614399644],
    },
    "spartan_mjx": {
        "grip": [42.50000114738941, 42.50000114738941],
        "ring_pos": [-0.49749010129355864, 6.200232295817593],
        "ring_quat": [62.616423902451096, 115.41919302156194],
        "tip": [16.88385344512062, 25.219912179920357],
        "tip_vel": [3.0887674196856096, 18.57608794781845],
    },
}


def _digest(a) -> str:
    a = np.ascontiguousarray(np.asarray(a))
    h = hashlib.sha256(f"{a.dtype}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:16]


def _summary(a) -> list[float]:
    a = np.asarray(a, np.float64)
    return [float(a.sum()), float(np.abs(a).sum())]


# The SPARTAN rollouts run with the settings the digests were recorded with: the per-phase
# skill and misses off (``sims.users.at_phase`` with ones, which must leave every bit of the
# recorded operators unchanged), the misaimed releases and pauses at scale 1, the pauses
# independent of the pace and the novice habits off (``sim.novice`` 0: none of their draws
# fires, which must leave every bit unchanged too).
_RECORDED_SETTINGS = (
    "sim.novice=0.0",
    "sim.phase_spread=0.0",
    "sim.place_miss_scale=1.0",
    "sim.pause_scale=1.0",
    "sim.pause_pace=0.0",
)


def spartan_mjc(seconds: float, episodes: int, bimanual: bool = False, novice=None) -> dict:
    """``novice`` None: the recorded settings (the habits off); a number: the config's own
    settings with ``sim.novice`` at that level."""
    from sims import spartan_task

    sets = ["sim.physics=mujoco", f"sim.episode_s_max={seconds}"]
    sets += list(_RECORDED_SETTINGS) if novice is None else [f"sim.novice={novice}"]
    if bimanual:
        sets.append("sim.bimanual=1.0")
    cfg = load_config("spartan:tiny", sets)
    return dict(spartan_task.make_chunk_runner(cfg)(np.arange(episodes)))


def spartan_mjx() -> dict:
    from sims import rollout, spartan_task

    cfg = load_config("spartan:tiny", ["sim.physics=mjx", *_RECORDED_SETTINGS])
    env = spartan_task.env_of(cfg)
    users = spartan_task.episode_users(cfg, spartan_task.users_of(cfg), np.arange(1))
    user = jax.tree_util.tree_map(lambda a: a[0], users)
    traj, end = jax.jit(lambda u, k: rollout.rollout(env, u, k, 25))(
        user, spartan_task.episode_key(cfg, 0)
    )
    out = {k: np.asarray(getattr(traj, k)) for k in traj.__dataclass_fields__}
    out["end"] = np.asarray(end)
    return out


def saras_mjx() -> dict:
    from sims import saras_task

    cfg = load_config("configs/saras.py:tiny", ["sim.episode_s_max=4.0", "sim.adversarial=True"])
    return dict(saras_task.make_chunk_runner(cfg)(np.arange(2)))


def saras_mjc(seconds: float = 20.0) -> dict:
    from sims import saras_operators as O
    from sims import saras_task
    from sims.mjc_physics import MjcScenes, home_tip, host_state, ring_qpos0

    cfg = load_config("configs/saras.py:tiny")
    env = saras_task.env_of(cfg)
    ms_users, as_users = saras_task.users_of(cfg)
    n, c = int(round(seconds / env.ctrl_dt)), 2
    tip0 = jnp.asarray(home_tip())

    @jax.jit
    @jax.vmap
    def start(i):
        k_task, k_run = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), i))
        spec, ring_pos, ring_yaw, _ = saras_task.sample_task(k_task, i, True, i == 1)
        pos, quat = env.mocap_poses(tip0, jnp.ones(2))
        return spec, ring_qpos0(ring_pos, ring_yaw), pos, quat, jax.random.split(k_run, n)

    @jax.jit
    @jax.vmap
    def first_half(i, hs, ms, as_, spec, key):
        pick = lambda u: jax.tree_util.tree_map(lambda a: a[i % cfg.users], u)
        ms, as_, action, act = O.operator_step(
            pick(ms_users), pick(as_users), ms, as_, hs, spec, key, env.ctrl_dt
        )
        return ms, as_, act, env.tick_writes(hs, action)

    @jax.jit
    @jax.vmap
    def second_half(hs, tip, grip, vel, ring_pos, ring_quat, qvel):
        hs = hs.replace(ring_pos=ring_pos, ring_quat=ring_quat, qvel=qvel)
        return env.finish_tick(hs, tip, grip, vel)

    idx = jnp.arange(c)
    spec, qpos0, mpos, mquat, keys = start(idx)
    keys = np.asarray(keys)
    scenes = MjcScenes(env, c, 2)
    rec = {k: [] for k in ("ring_pos", "ring_quat", "tip", "grip", "held", "action", "mode")}
    try:
        scenes.reset(np.asarray(qpos0), np.asarray(mpos), np.asarray(mquat))
        rp, rq, qv = scenes.read()
        hs = jax.vmap(host_state)(jnp.tile(tip0, (c, 1, 1)), rp, rq, qv)
        ms = jax.vmap(lambda _: O.init_surgeon())(idx)
        as_ = jax.vmap(lambda _: O.init_assistant())(idx)
        for t in range(n):
            for k in ("ring_pos", "ring_quat", "tip", "grip", "held"):
                rec[k].append(np.asarray(getattr(hs, k)))
            ms, as_, act, w = first_half(idx, hs, ms, as_, spec, jnp.asarray(keys[:, t]))
            rec["action"].append(np.asarray(act))
            rec["mode"].append(np.stack([np.asarray(ms.mode), np.asarray(as_.mode)], 1))
            w = jax.device_get(w)
            scenes.step(w, active=np.ones(c, bool))
            rp, rq, qv = scenes.read()
            hs = second_half(hs, w["tip"], w["grip"], w["vel"], rp, rq, qv)
    finally:
        scenes.close()
    return {k: np.stack(v, 1) for k, v in rec.items()}


RUNS = {
    "spartan_bimanual_mjc": lambda: spartan_mjc(25.0, 2, bimanual=True),
    # The config's settings with the novice habits three times as likely (pinned when they
    # were added; the same compiled program as the run above).
    "spartan_novice_mjc": lambda: spartan_mjc(25.0, 2, bimanual=True, novice=3.0),
    "saras_mjc": saras_mjc,
    # slow
    "spartan_mjc": lambda: spartan_mjc(40.0, 3),
    "spartan_long_mjc": lambda: spartan_mjc(150.0, 2, bimanual=True),
    "saras_long_mjc": lambda: saras_mjc(40.0),
    "spartan_mjx": spartan_mjx,
    "saras_mjx": saras_mjx,
}


def _check(name: str) -> None:
    out = RUNS[name]()
    want, sums = DIGESTS[name], SUMMARIES[name]
    assert sorted(out) == sorted(want)
    floats = []
    for k, a in out.items():
        if _digest(a) == want[k]:
            continue
        a = np.asarray(a)
        assert np.issubdtype(a.dtype, np.floating), f"{name}: {k} (integers) differ"
        floats.append(k)
        np.testing.assert_allclose(_summary(a), sums[k], atol=FLOAT_ATOL, err_msg=f"{name}: {k}")
    if floats:  # shown in pytest's warnings summary
        warnings.warn(
            f"{name}: {floats} match to {FLOAT_ATOL} (sums), not bit for bit", stacklevel=2
        )


@pytest.mark.parametrize("name", ["spartan_bimanual_mjc", "spartan_novice_mjc", "saras_mjc"])
def test_operator_rollouts_match_the_recorded_checksums(name):
    _check(name)


@pytest.mark.long  # minutes of MJX compile and whole episodes: `pytest -m long tests`
@pytest.mark.parametrize(
    "name", ["spartan_mjc", "spartan_long_mjc", "saras_long_mjc", "spartan_mjx", "saras_mjx"]
)
def test_longer_and_mjx_rollouts_match_the_recorded_checksums(name):
    _check(name)


if __name__ == "__main__":
    import sys
    import time

    for name in sys.argv[1:] or RUNS:
        t0 = time.time()
        out = RUNS[name]()
        print(f"# {name}: {time.time() - t0:.1f} s", file=sys.stderr)
        for k, a in sorted(out.items()):
            a = np.asarray(a)
            print(f"# {k} {a.dtype} {a.shape}", file=sys.stderr)
        print(
            f"{name!r}: {{"
            + ", ".join(f"{k!r}: {_digest(a)!r}" for k, a in sorted(out.items()))
            + "},"
        )
        print(
            f"SUM {name!r}: {{"
            + ", ".join(
                f"{k!r}: {_summary(a)!r}"
                for k, a in sorted(out.items())
                if np.issubdtype(np.asarray(a).dtype, np.floating)
            )
            + "},"
        )
