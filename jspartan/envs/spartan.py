"""``SpartanPegRing``: the SPARTAN peg-and-ring transfer with both arms driven by the agent.

The board starts in a random phase-0 configuration (:func:`sims.rollout.initial_rings`).
The agent moves both instruments; the task is the SPARTAN sequence of board
configurations 1..5 (:mod:`sims.board_state`), each completed when every ring rests,
free, where the configuration wants it. The phase label follows the dataset's rule
(:func:`sims.rollout.next_phase`): phases are reached in order.

Action, (10,) in [-1, 1]: per arm (left, right) ``vx, vy, vz, vroll, grip``; velocities
are scaled by ``v_max`` / ``roll_max`` of the physics and the gripper command maps
[-1, 1] to an opening of [0, 1] (1 = open).

Observation, (39,): tip x, y, z per arm (6, m); tip roll per arm (2, rad); gripper
opening per arm (2); ring centres (12, m); held ring per arm, one-hot over
{none, ring 0..3} (10); phase one-hot (6); elapsed fraction of the episode (1).

Reward: +1 for each phase reached on this step, minus ``action_cost`` x |action|^2.
Done: phase 5 reached, or ``episode_s`` elapsed (``info["truncation"]`` = 1).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import ml_collections

from jspartan.envs.base import Env, State
from sims import board_state, spartan_task
from sims import rollout as rollout_lib
from sims.kinematic_env import KinematicEnv

__all__ = ["SpartanPegRing", "default_config"]

N_PHASES = 6
N_RINGS = 4


def default_config() -> ml_collections.ConfigDict:
    """The task as the dataset simulates it: MJX physics, 10 Hz control, 6-minute cap."""
    c = ml_collections.ConfigDict()
    c.physics = "mjx"  # or "kinematic" (sims.kinematic_env: fast, for CPU tests)
    c.substeps = 50  # 2 ms physics steps per 10 Hz control tick
    c.solver = "loops"  # sims.env.solver_mode: loops, unrolled, scanned, auto
    c.episode_s = 360.0
    c.action_cost = 1e-3
    return c


def _physics(config):
    if config.physics == "mjx":
        return spartan_task.make_env(int(config.substeps), config.solver)
    if config.physics == "kinematic":
        return KinematicEnv(int(config.substeps))
    raise ValueError(f"physics={config.physics!r}: use 'mjx' or 'kinematic'")


class SpartanPegRing(Env):
    """The SPARTAN task as a registry environment (see the module docstring)."""

    action_size = 10
    observation_size = 39

    def __init__(self, config: ml_collections.ConfigDict | None = None):
        super().__init__(config or default_config())
        self.physics = _physics(self.config)
        self.n_ticks = int(round(float(self.config.episode_s) / self.physics.ctrl_dt))
        self.action_cost = float(self.config.action_cost)

    # ---------------------------------------------------------------- helpers
    def _next_phase(self, before, after, phase):
        if hasattr(after, "data"):  # MJX: the dataset's rule, ring speeds from qvel
            return rollout_lib.next_phase(after, phase)
        # Kinematic scene: ring speeds from the tick's displacement.
        speed = jnp.linalg.norm(after.ring_pos - before.ring_pos, axis=-1) / self.ctrl_dt
        nxt = jnp.minimum(phase + 1, N_PHASES - 1)
        reached = board_state.configuration_holds(after.ring_pos, speed, after.held >= 0, nxt)
        return phase + (reached & (phase < N_PHASES - 1)).astype(jnp.int32)

    def _obs(self, scene, phase) -> jax.Array:
        held = jax.nn.one_hot(scene.held + 1, N_RINGS + 1)  # (2, 5): none, ring 0..3
        return jnp.concatenate(
            [
                scene.tip[:, :3].reshape(-1),
                scene.tip[:, 3],
                scene.grip,
                scene.ring_pos.reshape(-1),
                held.reshape(-1),
                jax.nn.one_hot(phase, N_PHASES),
                (scene.tick / self.n_ticks)[None],
            ]
        ).astype(jnp.float32)

    def _command(self, action) -> jax.Array:
        """(10,) in [-1, 1] -> the physics' (2, 5) action row per arm."""
        a = jnp.clip(jnp.nan_to_num(action.reshape(2, 5)), -1.0, 1.0)
        p = self.physics
        return jnp.concatenate(
            [a[:, :3] * p.v_max, a[:, 3:4] * p.roll_max, 0.5 * (a[:, 4:] + 1.0)], axis=1
        )

    def _metrics(self, scene, phase, gain):
        return {
            "phase": phase.astype(jnp.float32),
            "phase_gain": gain.astype(jnp.float32),
            "rings_held": jnp.sum(scene.held >= 0).astype(jnp.float32),
        }

    # ---------------------------------------------------------------- API
    def reset(self, rng: jax.Array) -> State:
        """A random phase-0 board with both instruments at home."""
        rng, k_init = jax.random.split(rng)
        ring_pos, ring_yaw = rollout_lib.initial_rings(k_init)
        scene = self.physics.reset(ring_pos, ring_yaw)
        phase = jnp.zeros((), jnp.int32)
        zero = jnp.zeros((), jnp.float32)
        return State(
            data=scene,
            obs=self._obs(scene, phase),
            reward=zero,
            done=zero,
            metrics=self._metrics(scene, phase, zero),
            info={"rng": rng, "phase": phase, "truncation": zero},
        )

    def step(self, state: State, action: jax.Array) -> State:
        """One 10 Hz control tick of both arms (``substeps`` physics steps)."""
        before = state.data
        scene = self.physics.step(before, self._command(action))
        phase = self._next_phase(before, scene, state.info["phase"])
        gain = (phase - state.info["phase"]).astype(jnp.float32)
        reward = gain - self.action_cost * jnp.sum(jnp.clip(action, -1.0, 1.0) ** 2)
        timeout = scene.tick >= self.n_ticks
        done = (phase >= N_PHASES - 1) | timeout
        info = {
            "rng": state.info["rng"],
            "phase": phase,
            "truncation": (timeout & (phase < N_PHASES - 1)).astype(jnp.float32),
        }
        return state.replace(
            data=scene,
            obs=self._obs(scene, phase),
            reward=reward.astype(jnp.float32),
            done=done.astype(jnp.float32),
            metrics=self._metrics(scene, phase, gain),
            info=info,
        )
