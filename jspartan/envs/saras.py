"""``SarasHandover``: the SARAS ring handover with the agent as the assistant arm.

The main surgeon (left arm) is scripted (:func:`sims.saras_operators.surgeon_step`: it
picks the ring, shows it to the camera, brings it to the exchange area and releases it
once the right arm holds it; adversarial with probability ``adversarial``). The agent
drives the assistant (right arm): grasp the ring from the surgeon, carry it to the
square of its colour, release it there. The task is randomised per episode as the
closed loop does (:meth:`jspartan.loop.ClosedLoop.reset`): ring colour and position,
plate orientation, the surgeon's user parameters.

Action, (5,) in [-1, 1]: the assistant's ``vx, vy, vz, vroll, grip``; velocities are
scaled by ``v_max`` / ``roll_max`` of the physics, the gripper command maps [-1, 1] to
an opening of [0, 1] (1 = open).

Observation, (33,): assistant tip x, y, z, roll (4); assistant gripper opening (1);
assistant holds the ring (1); surgeon tip x, y, z, roll (4) and tip velocity (4);
surgeon gripper opening (1); ring centre (3); the assistant's grasp point on the ring
(3); the tip position that puts the held ring over its square (3); the current
ground-truth action A01..A08 one-hot (8, :func:`jspartan.loop.true_stage`: what an
oracle perception reports); elapsed fraction of the episode (1). Positions in m.

Reward: ``progress`` x the change of handover progress (0 surgeon working, 1 A04
approach, 2 A05 grasp, 3 A06 carry, 4 A07 drop, 5 A08 released; a ring dropped on the
way goes back to 1, a negative reward); ``delivered`` once the ring rests on its square
with nobody holding it; minus ``collision`` while the two instruments' capsules
(trocar to tip, shaft radius) are closer than ``d_s``; minus ``action_cost`` x
|action|^2.
Done: the ring delivered (:func:`jspartan.loop.delivered`), or ``episode_s`` elapsed
(``info["truncation"]`` = 1).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np

from jspartan import loop as loop_lib
from jspartan.envs.base import Env, State
from mpc import geometry
from sims import layout, saras_layout, saras_task
from sims import saras_operator_modes as SOM
from sims import saras_operators as operators
from sims.kinematic_env import KinematicEnv
from sims.users import sample_user

__all__ = ["SarasHandover", "default_config"]

AS, MS = saras_layout.AS_ARM, saras_layout.MS_ARM
# true_stage's stage (0, 3..7) -> handover progress 0..5.
_PROGRESS = np.array([0, 0, 0, 1, 2, 3, 4, 5], np.float32)


def default_config() -> ml_collections.ConfigDict:
    """The closed loop's evaluation setting (:func:`jspartan.loop.default_config`)."""
    loop = loop_lib.default_config()
    c = ml_collections.ConfigDict()
    c.physics = loop.physics  # "mjx", or "kinematic" (fast, for CPU tests)
    c.substeps = loop.substeps
    c.episode_s = loop.episode_s
    c.speed_scale = loop.speed_scale  # the surgeon's speed
    c.adversarial = loop.adversarial  # probability of an adversarial surgeon
    c.dawdle_s = loop.dawdle_s
    c.d_s = loop.mpc.d_s  # safety distance between the instruments (m)
    c.reward = ml_collections.ConfigDict(
        dict(progress=0.25, delivered=1.0, collision=0.1, action_cost=1e-3)
    )
    return c


def _physics(config):
    if config.physics == "mjx":
        return saras_task.make_env(int(config.substeps))
    if config.physics == "kinematic":
        return KinematicEnv(int(config.substeps))
    raise ValueError(f"physics={config.physics!r}: use 'mjx' or 'kinematic'")


class SarasHandover(Env):
    """The SARAS handover as a registry environment (see the module docstring)."""

    action_size = 5
    observation_size = 33

    def __init__(self, config: ml_collections.ConfigDict | None = None):
        super().__init__(config or default_config())
        c = self.config
        self.physics = _physics(c)
        self.n_ticks = int(round(float(c.episode_s) / self.physics.ctrl_dt))
        self.speed_scale, self.adversarial = float(c.speed_scale), float(c.adversarial)
        self.dawdle_s, self.d_s = float(c.dawdle_s), float(c.d_s)
        self.w = {k: float(v) for k, v in c.reward.items()}

    # ---------------------------------------------------------------- helpers
    def _distance(self, scene) -> jax.Array:
        """Surface distance of the two instruments' shafts (m)."""
        tro = jnp.asarray(layout.TROCARS)
        r = layout.SHAFT_RADIUS
        return geometry.capsule_distance(
            tro[AS], scene.tip[AS, :3], r, tro[MS], scene.tip[MS, :3], r
        )

    def _obs(self, scene, spec, true_action) -> jax.Array:
        g = SOM.goals(spec, scene)
        holds = (scene.held[AS] == spec.ring).astype(jnp.float32)
        return jnp.concatenate(
            [
                scene.tip[AS],
                scene.grip[AS, None],
                holds[None],
                scene.tip[MS],
                scene.tip_vel[MS],
                scene.grip[MS, None],
                g.ring,
                g.grasp,
                g.target_tip,
                jax.nn.one_hot(true_action, SOM.N_ACTIONS),
                (scene.tick / self.n_ticks)[None],
            ]
        ).astype(jnp.float32)

    def _command(self, action) -> jax.Array:
        """(5,) in [-1, 1] -> the physics' action row of the assistant."""
        a = jnp.clip(jnp.nan_to_num(action), -1.0, 1.0)
        p = self.physics
        return jnp.concatenate([a[:3] * p.v_max, a[3:4] * p.roll_max, 0.5 * (a[4:] + 1.0)])

    def _metrics(self, stage, distance, delivered):
        return {
            "progress": jnp.asarray(_PROGRESS)[stage],
            "distance_m": distance.astype(jnp.float32),
            "unsafe": (distance < self.d_s).astype(jnp.float32),
            "delivered": delivered.astype(jnp.float32),
        }

    # ---------------------------------------------------------------- API
    def reset(self, rng: jax.Array) -> State:
        """A new episode: ring, plate orientation, surgeon; both arms at home."""
        rng, k_task, k_user, k_adv = jax.random.split(rng, 4)
        spec, ring_pos, ring_yaw, _ = saras_task.sample_task(k_task, 0, False, False)
        adv = jax.random.uniform(k_adv) < self.adversarial
        spec = SOM.make_spec(spec.colour, spec.orient, adv, self.dawdle_s, spec.show_s)
        scene = self.physics.reset(ring_pos, ring_yaw)
        ms = operators.init_surgeon()
        stage, true_action = loop_lib.true_stage(
            jnp.zeros((), jnp.int32), ms.mode, scene, spec, SOM.goals(spec, scene)
        )
        zero = jnp.zeros((), jnp.float32)
        info = {
            "rng": rng,
            "spec": spec,
            "surgeon": sample_user(k_user, self.speed_scale),
            "ms": ms,
            "stage": stage,
            "truncation": zero,
        }
        return State(
            data=scene,
            obs=self._obs(scene, spec, true_action),
            reward=zero,
            done=zero,
            metrics=self._metrics(stage, self._distance(scene), jnp.zeros((), bool)),
            info=info,
        )

    def step(self, state: State, action: jax.Array) -> State:
        """One 10 Hz control tick: the scripted surgeon and the agent's assistant move."""
        info, scene = state.info, state.data
        rng, k_ms = jax.random.split(info["rng"])
        spec = info["spec"]
        ms, a_ms = operators.surgeon_step(
            info["surgeon"], info["ms"], scene, spec, k_ms, self.ctrl_dt
        )
        scene = self.physics.step(scene, jnp.stack([a_ms, self._command(action)]))
        g = SOM.goals(spec, scene)
        stage, true_action = loop_lib.true_stage(info["stage"], ms.mode, scene, spec, g)
        delivered = loop_lib.delivered(scene, spec, g)
        distance = self._distance(scene)
        w = self.w
        progress = jnp.asarray(_PROGRESS)
        reward = (
            w["progress"] * (progress[stage] - progress[info["stage"]])
            + w["delivered"] * delivered
            - w["collision"] * (distance < self.d_s)
            - w["action_cost"] * jnp.sum(jnp.clip(action, -1.0, 1.0) ** 2)
        )
        timeout = scene.tick >= self.n_ticks
        new_info = dict(
            info, rng=rng, ms=ms, stage=stage, truncation=(timeout & ~delivered).astype(jnp.float32)
        )
        return state.replace(
            data=scene,
            obs=self._obs(scene, spec, true_action),
            reward=reward.astype(jnp.float32),
            done=(delivered | timeout).astype(jnp.float32),
            metrics=self._metrics(stage, distance, delivered),
            info=new_info,
        )
