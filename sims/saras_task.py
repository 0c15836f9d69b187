"""The SARAS handover task as the dataset generator sees it (see :mod:`jspartan.data.generate`).

Per recording ``i`` (key ``fold_in(PRNGKey(seed), i)``), randomised as in the
paper's acquisition protocol: ring colour (``i % 3`` when ``sim.balanced``,
so 15 recordings give 5 per colour; else random), ring position and yaw on
the surgeon's half, target plate orientation, the operator team (MS and AS
users ``i % users``), and a render seed from which light, camera pose (within
``render.dr.cone_deg`` = 20 degrees), colour jitter and noise are drawn at
render time (:func:`render_params`). Only the ring of the chosen colour is in
play; the other three are parked behind the board, out of view
(:data:`sims.saras_layout.PARK_XY`).

Stored per episode (frames on axis 0, 10 Hz): ``ring_pos (T,4,3)``,
``ring_quat (T,4,4)``, ``tip (T,2,4)`` (x, y, z, roll), ``tip_vel (T,2,4)``,
``grip (T,2)`` (opening), ``held (T,2)``, ``action (T,)`` (0..7 = A01..A08),
``phase (T,)`` (0..2), ``mode (T,2)`` (operator modes), ``tip_meas (T,2,4)`` and
``grip_meas (T,2)`` (the kinematics as the arms' sensors read them, :class:`Sensor`: what
the networks see); scalars ``ring``,
``colour``, ``orient``, ``render_seed``, ``user``, ``complete`` (ring released
on its square, the AS back home). The recording ends ``sim.hold_s`` after
the AS is back home.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sims import layout as L
from sims import render as R
from sims import saras_layout as S
from sims import saras_operator_modes as SOM
from sims import saras_operators as O
from sims import saras_scene
from sims.env import PegRingEnv, solver_mode
from sims.users import sample_users


@struct.dataclass
class SarasFrame:
    """One control tick (leading time axis in a trajectory)."""

    ring_pos: jax.Array  # (4, 3)
    ring_quat: jax.Array  # (4, 4)
    tip: jax.Array  # (2, 4)
    tip_vel: jax.Array  # (2, 4)
    grip: jax.Array  # (2,)
    held: jax.Array  # (2,) int32
    action: jax.Array  # () int32, 0..7
    phase: jax.Array  # () int32, 0..2
    mode: jax.Array  # (2,) int32 MS mode, AS mode
    tip_meas: jax.Array = None  # (2, 4) the tip as the arms' encoders read it (bias + noise)
    grip_meas: jax.Array = None  # (2,) the jaw opening as read (gain, offset, noise; in [0, 1])


# The arms' kinematic sensors (per recording; times ``sim.variability``): a constant bias per
# arm and axis (normal, m), white noise per frame (m), the jaw reading
# ``clip(gain * opening + offset + noise, 0, 1)`` with gain and offset uniform per arm.
SENSOR_BIAS_SD = 0.002
SENSOR_NOISE_SD = 0.0007
GRIP_GAIN_RANGE = (0.8, 1.1)
GRIP_OFFSET_RANGE = (-0.15, 0.1)
GRIP_NOISE_SD = 0.03


@struct.dataclass
class Sensor:
    """One recording's kinematic sensors (see ``SENSOR_*``): bias (2, 3), noise (), grip
    gain (2,), grip offset (2,), grip noise ()."""

    bias: jax.Array
    noise: jax.Array
    grip_gain: jax.Array
    grip_offset: jax.Array
    grip_noise: jax.Array


def sample_sensor(key, scale=1.0) -> Sensor:
    k = jax.random.split(key, 3)
    u = lambda kk, r: jax.random.uniform(kk, (2,), minval=r[0], maxval=r[1])
    return Sensor(
        bias=scale * SENSOR_BIAS_SD * jax.random.normal(k[0], (2, 3)),
        noise=jnp.asarray(scale * SENSOR_NOISE_SD, jnp.float32),
        grip_gain=1.0 + scale * (u(k[1], GRIP_GAIN_RANGE) - 1.0),
        grip_offset=scale * u(k[2], GRIP_OFFSET_RANGE),
        grip_noise=jnp.asarray(scale * GRIP_NOISE_SD, jnp.float32),
    )


def measure(sensor: Sensor, tip, grip, key):
    """(tip_meas (2, 4), grip_meas (2,)) of the true ``tip`` (2, 4) and ``grip`` (2,)."""
    k1, k2 = jax.random.split(key)
    xyz = tip[:, :3] + sensor.bias + sensor.noise * jax.random.normal(k1, (2, 3))
    g = (
        sensor.grip_gain * grip
        + sensor.grip_offset
        + sensor.grip_noise * jax.random.normal(k2, (2,))
    )
    return jnp.concatenate([xyz, tip[:, 3:]], 1), jnp.clip(g, 0.0, 1.0)


@functools.lru_cache(maxsize=8)
def make_env(substeps: int, solver: str = "loops") -> PegRingEnv:
    return PegRingEnv("saras", substeps=substeps, solver=solver_mode(solver))


def env_of(cfg) -> PegRingEnv:
    return make_env(int(cfg.sim.substeps), cfg.sim.get("solver", "loops"))


def fps(cfg) -> float:
    return 1.0 / make_env(int(cfg.sim.substeps)).ctrl_dt


def n_ticks(cfg) -> int:
    return int(round(cfg.sim.episode_s_max * fps(cfg)))


def users_of(cfg):
    """(MS users, AS users), each stacked over ``cfg.users`` (team i = both i-th users)."""
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), 10**6)
    k1, k2 = jax.random.split(key)
    s = cfg.sim.speed_scale
    return sample_users(k1, cfg.users, s), sample_users(k2, cfg.users, s)


def initial_ring(key):
    """A ring centre (3,) on the surgeon's half clear of the pegs, and a yaw ()."""
    kx, ky = jax.random.split(key)
    xy = jax.random.uniform(kx, (16, 2), minval=S.RING_AREA_LO, maxval=S.RING_AREA_HI)
    d = jnp.linalg.norm(xy[:, None] - jnp.asarray(L.PEG_XY)[None], axis=-1).min(-1)
    i = jnp.argmax(d > S.PEG_CLEARANCE)
    pos = jnp.append(xy[i], L.RING_TUBE + 1e-4)
    return pos, jax.random.uniform(ky, (), maxval=2 * jnp.pi)


def sample_task(key, index, balanced: bool, adversarial: bool = False, variability=1.0):
    """Per-recording randomisation: (TaskSpec, ring_pos (4,3), ring_yaw (4,), render_seed).

    ``variability`` scales the operators' departures from the nominal task
    (:func:`sims.saras_operators.sample_variability`; 0: none)."""
    kc, ko, kr, ks, kshow = jax.random.split(key, 5)
    colour = jnp.where(balanced, index % 3, jax.random.randint(kc, (), 0, 3))
    orient = jax.random.randint(ko, (), 0, S.N_ORIENT)
    spec = SOM.make_spec(
        colour,
        orient,
        adversarial,
        show_s=jax.random.uniform(kshow, (), minval=0.3, maxval=0.8),
        var=SOM.sample_variability(jax.random.fold_in(key, 7), variability),
    )
    pos, yaw = initial_ring(kr)
    park = jnp.concatenate([jnp.asarray(S.PARK_XY), jnp.full((4, 1), L.RING_TUBE + 1e-4)], 1)
    active = jnp.arange(4) == spec.ring
    ring_pos = jnp.where(active[:, None], pos[None], park)
    ring_yaw = jnp.where(active, yaw, 0.0)
    seed = jax.random.randint(ks, (), 0, 2**31 - 1)
    return spec, ring_pos, ring_yaw, seed


def rollout(
    env: PegRingEnv,
    ms_user,
    as_user,
    spec: SOM.TaskSpec,
    ring_pos,
    ring_yaw,
    key,
    n: int,
    hold_s: float = 1.0,
    sensor: Sensor | None = None,
):
    """One recording with both arms scripted: (SarasFrame stacked over n ticks, end tick).

    Frame ``t`` holds the scene after tick ``t`` and the label of the modes the arms were in
    during that tick (those that commanded its motion), so a label begins with the first
    frame that shows its movement. ``sensor``: the kinematic sensors (None: exact readings).
    """
    state = env.reset(ring_pos, ring_yaw)
    sensor = sample_sensor(jax.random.PRNGKey(0), 0.0) if sensor is None else sensor

    def tick(carry, k):
        state, ms, as_ = carry
        k_op, k_meas = jax.random.split(k)
        act = SOM.action_of(ms.mode, as_.mode)
        modes = jnp.stack([ms.mode, as_.mode])
        ms, as_, action, _ = O.operator_step(
            ms_user, as_user, ms, as_, state, spec, k_op, env.ctrl_dt
        )
        state = env.step(state, action)
        tip_meas, grip_meas = measure(sensor, state.tip, state.grip, k_meas)
        frame = SarasFrame(
            ring_pos=state.ring_pos,
            ring_quat=state.ring_quat,
            tip=state.tip,
            tip_vel=state.tip_vel,
            grip=state.grip,
            held=state.held,
            action=act,
            phase=SOM.phase_of(act),
            mode=modes,
            tip_meas=tip_meas,
            grip_meas=grip_meas,
        )
        return (state, ms, as_), frame

    carry = (state, O.init_surgeon(), O.init_assistant())
    _, traj = jax.lax.scan(tick, carry, jax.random.split(key, n))
    done = traj.mode[:, 1] == SOM.AS_DONE
    end = jnp.where(jnp.any(done), jnp.argmax(done) + int(round(hold_s / env.ctrl_dt)), n)
    return traj, jnp.minimum(end, n).astype(jnp.int32)


def make_chunk_runner(cfg):
    """Returns ``run(indices (C,), progress=None) -> dict of numpy arrays (C, T, ...)`` (one
    compile; ``progress(ticks)`` is called once, when the chunk is done)."""
    env = env_of(cfg)
    ms_users, as_users = users_of(cfg)
    n, hold = n_ticks(cfg), float(cfg.sim.hold_s)
    balanced, adv = bool(cfg.sim.balanced), bool(cfg.sim.adversarial)
    var = float(cfg.sim.get("variability", 1.0))

    def one(i):
        pick = lambda u: jax.tree_util.tree_map(lambda a: a[i % cfg.users], u)
        k_task, k_run = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(cfg.seed), i))
        spec, ring_pos, ring_yaw, seed = sample_task(k_task, i, balanced, adv, var)
        sensor = sample_sensor(jax.random.fold_in(k_task, 11), var)
        traj, end = rollout(
            env, pick(ms_users), pick(as_users), spec, ring_pos, ring_yaw, k_run, n, hold, sensor
        )
        return traj, end, spec, seed

    batched = jax.jit(jax.vmap(one))

    def run(indices, progress=None):
        traj, end, spec, seed = batched(jnp.asarray(indices, jnp.int32))
        if progress is not None:
            progress(n)
        out = {k: np.asarray(getattr(traj, k)) for k in traj.__dataclass_fields__}
        out.update(
            end=np.asarray(end),
            ring=np.asarray(spec.ring),
            colour=np.asarray(spec.colour),
            orient=np.asarray(spec.orient),
            render_seed=np.asarray(seed),
        )
        return out

    return run


_DTYPES = {"held": np.int8, "action": np.int8, "phase": np.int8, "mode": np.int8}
_SCALARS = {"ring": np.int32, "colour": np.int32, "orient": np.int32, "render_seed": np.int64}


def on_target(ring_pos, colour, orient) -> bool:
    """The ring rests inside the square of its colour."""
    sq = S.square_xy_np(int(orient))[int(colour)]
    return bool(np.all(np.abs(ring_pos[:2] - sq) < S.SQUARE_HALF) and ring_pos[2] < 0.006)


def finish_episode(cfg, i, arrays):
    end = int(arrays.pop("end"))
    out = {k: np.asarray(arrays.pop(k)).astype(t) for k, t in _SCALARS.items()}
    for k, v in arrays.items():
        out[k] = v[:end].astype(_DTYPES.get(k, np.float32))
    out["user"] = np.int32(i % cfg.users)
    last = out["ring_pos"][-1, int(out["ring"])]
    done = out["mode"][-1, 1] == SOM.AS_DONE
    out["complete"] = np.bool_(done and on_target(last, out["colour"], out["orient"]))
    return out


def episode_summary(arrays):
    return {
        "complete": bool(arrays["complete"]),
        "colour": S.COLOURS[int(arrays["colour"])],
        "orient": int(arrays["orient"]),
    }


def dataset_meta(cfg):
    return {
        "fps": fps(cfg),
        "actions": list(SOM.ACTIONS),
        "phases": list(SOM.PHASES),
        "colours": list(S.COLOURS),
    }


# ----------------------------------------------------------------- rendering
def scalar(x):
    """A stored per-episode scalar (the dataset writer keeps them as shape (1,))."""
    return np.asarray(x).reshape(-1)[0]


def render_params(dr_cfg, render_seed: int, orient: int, randomize: bool = True):
    """The recording's :class:`sims.render.RenderParams` (light, camera cone, jitter, noise)."""
    scene = saras_scene.render_scene(int(orient))
    if not randomize:
        return R.nominal_render_params(scene)
    return R.sample_render_params(jax.random.PRNGKey(int(render_seed)), dr_cfg, scene)


@functools.cache
def _render_fn(orient: int, height: int, width: int):
    scene = saras_scene.render_scene(orient)

    def one(frame, params, t):
        img = R.render(
            frame, params, height, width, key=jax.random.fold_in(params.noise_key, t), scene=scene
        )
        return jnp.round(img * 255.0).astype(jnp.uint8)

    return jax.jit(jax.vmap(one, in_axes=(0, None, 0)))


def render_episode(ep: dict, render_cfg, height: int, width: int, chunk: int = 64) -> np.ndarray:
    """Frames (T, H, W, 3) uint8 of a stored episode under its own render params."""
    orient = int(scalar(ep["orient"]))
    params = render_params(
        render_cfg.dr, int(scalar(ep["render_seed"])), orient, bool(render_cfg.randomize)
    )
    fn = _render_fn(orient, int(height), int(width))
    n = len(ep["action"])
    out = []
    for s in range(0, n, chunk):
        idx = np.arange(s, s + chunk).clip(max=n - 1)  # fixed chunk: one compile
        frame = SarasFrame(
            ring_pos=jnp.asarray(ep["ring_pos"][idx]),
            ring_quat=jnp.asarray(ep["ring_quat"][idx]),
            tip=jnp.asarray(ep["tip"][idx]),
            tip_vel=None,
            grip=jnp.asarray(ep["grip"][idx]),
            held=None,
            action=None,
            phase=None,
            mode=None,
            tip_meas=None,
            grip_meas=None,
        )
        out.append(np.asarray(fn(frame, params, jnp.asarray(idx)))[: min(chunk, n - s)])
    return np.concatenate(out)


def runs(x):
    """Run-length encoding of a label sequence: (label of each run, its length)."""
    x = np.asarray(x)
    change = np.flatnonzero(np.diff(x)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(x)]])
    return x[starts], ends - starts
