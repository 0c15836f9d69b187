"""The SARAS closed loop (paper Fig. 1): perception -> supervisor -> MPC -> assistant.

Two rates: a *frame* (10 Hz, ``substeps`` x 2 ms: the camera, the perception and
the scripted surgeon's decisions) holds ``control_ticks`` control ticks (50 Hz by
default: the supervisor and the MPC), so that the MPC's reachable-set margin
d_s + v_bar ctrl_dt stays small. One control tick:

1. the ground-truth action of the scene (:func:`true_stage`: the scripted
   surgeon's mode and the physical state of the handover) is updated (it feeds
   the oracle and noisy perceptions and the metrics; the model row never reads it);
2. on the first tick of a frame, perception gives (action, confidence) from the
   current scene, held until the next frame: ``oracle``
   (ground truth, confidence 1), ``noisy`` (ground truth with bursts of
   confusion with an adjacent action and confidence dips, plus rare
   dropouts below T_l) or ``model`` (the frame is rendered with the jittable
   ray caster under the episode's randomised camera and light, and the
   streaming EdSkResNet, :class:`jspartan.streaming.SarasStreamer`, reads it
   with both arms' kinematics);
3. the supervisor (:mod:`jspartan.supervisor`) updates its state; its goal
   and alpha = confidence (when stopped: the current tip and ``yield_alpha``,
   0 by default) go to ``mpc.solve`` with the surgeon's measured instrument
   [trocar, tip] as the obstacle (and its constant-velocity prediction for the
   plan); the MPC certifies each step against every surgeon pose reachable at
   ``v_bar`` and evades at up to ``v_evade`` in every state (:mod:`mpc.solver`);
4. the scripted surgeon (:func:`sims.saras_operators.surgeon_step`, optionally
   adversarial: cuts into the assistant's path, dawdles at the exchange; it
   decides once per frame and holds its velocity) and the MPC velocity drive the
   scene through ``substeps / control_ticks`` physics steps.

Safety metrics are measured along the path: each tick's distance is the minimum
over ``PATH_SAMPLES`` sub-samples of both instruments within the tick.

An episode is one ``lax.scan`` over ticks; ``ClosedLoop.run`` vmaps episodes. An
optional :class:`jspartan.perturb.Perturbation` per episode offsets the perceived
confidence and the surgeon's tip path within stated bounds (``jspartan falsify``).
Physics: ``"mjx"`` (:class:`sims.env.PegRingEnv`) or ``"kinematic"``
(:class:`sims.kinematic_env.KinematicEnv`: the same grasp rule, rings follow the gripper and
drop straight onto the table when released; fast and smooth, for CPU tests
and for differentiating through the loop in ``training/tune_mpc.py``).

Static background: the board, pegs and target squares do not move, and the
camera is fixed within an episode, so the renderer's full-image static cast
is done once per episode at reset (for the episode's plate orientation) and
only the moving bodies are cast per frame (:func:`render_frame`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import ml_collections
from flax import struct

import mpc
from configs import saras as saras_config
from jspartan import perturb as PT
from jspartan import supervisor as SV
from jspartan.data.kinematics import KIN_CENTRE, KIN_SCALE
from jspartan.models import EdSkResNet
from jspartan.streaming import SarasStreamer, SarasStreamState
from sims import layout as L
from sims import render as sim_render
from sims import rotations as R
from sims import saras_layout as S
from sims import saras_operator_arm as SOA
from sims import saras_operator_modes as SOM
from sims import saras_operators as O
from sims import saras_scene
from sims import saras_task as T
from sims import tool_geometry as TG
from sims.kinematic_env import KinematicEnv
from sims.saras_operator_modes import MS_ACTION
from sims.users import sample_user

__all__ = [
    "default_config",
    "tiny_config",
    "ClosedLoop",
    "Carry",
    "TickOut",
    "true_stage",
    "render_frame",
    "kinematics",
    "PERCEPTION_MODES",
    "instrument_distance",
]

PERCEPTION_MODES = ("model", "oracle", "noisy")
PATH_SAMPLES = 8  # sub-samples per control tick of the along-path distance


def default_config() -> ml_collections.ConfigDict:
    """The closed-loop evaluation: 30 s episodes, MJX physics, adversarial surgeons."""
    c = ml_collections.ConfigDict()
    c.perception = "oracle"
    c.physics = "mjx"
    c.substeps = 50  # 2 ms physics steps per 10 Hz frame (camera, perception, surgeon)
    c.control_ticks = 5  # supervisor + MPC ticks per frame: 50 Hz control (1: 10 Hz)
    # The surgeon model: every point of the surgeon's instrument moves at <= v_bar (m/s).
    c.v_bar = saras_config.sim_config().surgeon_speed_max
    # Evasion speed bound (m/s), in every state, independent of confidence: above v_bar, so
    # that the arm can move away from a surgeon at v_bar (below the env's 0.08 per axis).
    c.v_evade = 0.075
    c.episode_s = 40.0  # the surgeon alone takes 10-20 s; `bench loop` runs 30 s episodes
    c.speed_scale = 1.7  # surgeon speed, as configs/saras.py (recordings of ~20 s)
    c.adversarial = 1.0  # fraction of episodes with an adversarial surgeon
    c.dawdle_s = 3.0
    c.image_size = 128
    c.randomize_render = True
    c.idle_wiggle = 0.002
    # Stopped (Error/UserInput) arm: its goal is the current tip, tracked at alpha =
    # yield_alpha (0: the plan is a standstill); it moves away from the surgeon when the
    # reachable-set certificate needs it, at up to v_evade (the MPC's evasion).
    c.yield_alpha = 0.0
    c.sup = ml_collections.ConfigDict(
        dict(t_low=1.0 / 8.0, t_high=0.85, m_tol_s=SV.M_TOL_S, user_delay_s=2.0, error_resume=True)
    )
    # MPCConfig overrides; radii = the instruments' shaft radius (sims.layout.SHAFT_RADIUS).
    c.mpc = ml_collections.ConfigDict(
        dict(horizon=10, iterations=40, radius_own=L.SHAFT_RADIUS, radius_obstacle=L.SHAFT_RADIUS,
             d_s=0.004, n_sweep=8)
    )  # fmt: skip
    c.noise = ml_collections.ConfigDict(
        dict(
            confuse_rate=0.15,  # bursts per second of confusion with an adjacent action
            dip_rate=0.15,  # bursts per second of a confidence dip on the right action
            burst_s=0.8,  # mean burst length
            burst_conf=(0.35, 0.85),  # confidence during a burst
            nominal_conf=(0.88, 1.0),
            dropout_rate=0.002,  # per second: confidence below T_l (a system failure)
        )
    )
    return c


def tiny_config() -> ml_collections.ConfigDict:
    """Tests: kinematic physics, short episodes, 32x32 frames."""
    c = default_config()
    c.physics = "kinematic"
    c.episode_s = 3.0
    c.image_size = 32
    c.mpc.iterations = 10
    c.mpc.horizon = 4
    return c


# ------------------------------------------------------------------ ground truth
def true_stage(stage, ms_mode, env, spec: SOM.TaskSpec, g: SOM.Goals):
    """Ground-truth progress of the handover and the current action (0..7).

    ``stage`` is 0 while the surgeon works (the action is the surgeon's mode's:
    A01-A03), then the assistant's action id 3..7. Labels follow the data's
    conventions (:mod:`sims.saras_operators`): A04 once the surgeon waits at the
    exchange; A05 from the tip within 6 mm of its grasp point; A06 once the
    assistant alone holds the ring; A07 once the ring is within 3 mm of its
    square's centre; A08 after the release. A ring dropped on the way sends the
    stage back to A04. Returns (stage, action).
    """
    env, g = jax.lax.stop_gradient((env, g))  # labels are piecewise constant
    a_holds = env.held[S.AS_ARM] == spec.ring
    m_holds = env.held[S.MS_ARM] == spec.ring
    off_sq = jnp.linalg.norm(g.ring[:2] - g.square)
    near_grasp = jnp.linalg.norm(env.tip[S.AS_ARM, :3] - g.grasp) < 0.006
    s = stage
    s = jnp.where((s == 0) & (ms_mode >= SOM.MS_AT_EXCH), 3, s)
    s = jnp.where((s == 3) & (near_grasp | a_holds), 4, s)
    s = jnp.where((s == 4) & a_holds & ~m_holds, 5, s)
    s = jnp.where((s == 5) & a_holds & (off_sq < 0.003), 6, s)
    dropped = (s >= 5) & (s <= 6) & ~a_holds & ~m_holds & (off_sq > S.SQUARE_HALF)
    s = jnp.where(dropped, 3, s)
    s = jnp.where((s == 6) & ~a_holds, 7, s)
    action = jnp.where(s == 0, jnp.asarray(MS_ACTION)[ms_mode], s)
    return s.astype(jnp.int32), action.astype(jnp.int32)


def delivered(env, spec: SOM.TaskSpec, g: SOM.Goals):
    """The ring rests inside the square of its colour and nobody holds it."""
    inside = jnp.all(jnp.abs(g.ring[:2] - g.square) < S.SQUARE_HALF)
    return inside & (g.ring[2] < 0.006) & jnp.all(env.held != spec.ring)


def kinematics(env) -> jax.Array:
    """(8,) model kinematics: per arm x, y, z, gripper opening, normalised as in training."""
    k = jnp.concatenate([env.tip[:, :3], env.grip[:, None]], -1)
    return ((k - KIN_CENTRE) / KIN_SCALE).reshape(8)


def instrument_distance(tip, grip) -> jax.Array:
    """Surface distance [m] of the two instruments as built (diagnostic): each is its shaft
    (capsule trocar-tip, ``SHAFT_RADIUS``) and its two jaws (capsules of ``JAW_LENGTH`` from
    the tip along :func:`sims.tool_geometry.tool_poses`, ``JAW_RADIUS``). The MPC's model
    is the shafts alone (the distance the loop's safety metrics report).

    Args:
      tip: (2, 4) both tips; grip: (2,) openings.
    """
    _, jaw_q = TG.tool_poses(tip, grip)
    ends = tip[:, None, :3] + L.JAW_LENGTH * jaw_rotate(jaw_q)  # (2, 2, 3)
    tro = jnp.asarray(L.TROCARS)

    def parts(a):
        segs = jnp.stack([jnp.stack([tro[a], tip[a, :3]]),
                          jnp.stack([tip[a, :3], ends[a, 0]]),
                          jnp.stack([tip[a, :3], ends[a, 1]])])  # fmt: skip
        return segs, jnp.array([L.SHAFT_RADIUS, L.JAW_RADIUS, L.JAW_RADIUS])

    (sa, ra), (sb, rb) = parts(S.AS_ARM), parts(S.MS_ARM)
    d = jax.vmap(
        lambda p, r: jax.vmap(lambda q, t: mpc.segment_distance(p[0], p[1], q[0], q[1]) - r - t)(
            sb, rb
        )
    )(sa, ra)
    return jnp.min(d)


def jaw_rotate(jaw_q):
    """Unit directions (..., 3) of jaws with quaternions (..., 4): their local -z axis."""
    return R.rotate(jaw_q, jnp.array([0.0, 0.0, -1.0]))


# ------------------------------------------------------------------ rendering
@functools.partial(jax.jit, static_argnames=("height", "width", "scene"))
def render_frame(frame, params, bg, height: int, width: int, scene, key):
    """:func:`sims.render.render` with the static background ``bg`` precomputed, as uint8.

    ``bg``: :func:`sims.render.background` of ``params`` at this size (the camera is
    fixed within an episode); ``key``: the frame's pixel-noise key.
    """
    img = sim_render.render(frame, params, height, width, key=key, scene=scene, bg=bg)
    return jnp.round(img * 255.0).astype(jnp.uint8)


# ------------------------------------------------------------------ loop
@struct.dataclass
class Task:
    """Per-episode constants: task spec, surgeon, render params (model mode)."""

    spec: SOM.TaskSpec
    user: object
    render: object


@struct.dataclass
class Carry:
    """Per-episode scan carry."""

    env: object
    ms: SOA.ArmState
    sup: SV.SupervisorState
    mpc: mpc.MPCState
    perc: object  # noisy: (burst ticks, kind, offset, level); model: stream state + bg
    stage: jax.Array
    grip_cmd: jax.Array
    success_tick: jax.Array
    key: jax.Array
    ms_offset: jax.Array  # (3,) surgeon tip offset applied so far (``jspartan.perturb``)
    gate: jax.Array  # () in [0, 1], how far the offset is switched on
    action: jax.Array  # () the latest perceived action (held between frames)
    conf: jax.Array  # () its confidence
    a_ms: jax.Array  # (5,) the surgeon's command of the current frame
    fast: jax.Array  # () bool, the surgeon exceeded v_bar since the distance was last >= d_s


@struct.dataclass
class TickOut:
    """Per-tick record (leading time axis in a trajectory)."""

    mode: jax.Array  # supervisor state after the tick's update
    action: jax.Array  # perceived action
    confidence: jax.Array
    true_action: jax.Array
    alpha: jax.Array  # alpha given to the MPC
    u: jax.Array  # (4,) MPC command
    feasible: jax.Array  # the MPC certified the step (mpc.solver)
    distance: jax.Array  # capsule distance along the tick's path (min of PATH_SAMPLES)
    below_frac: jax.Array  # fraction of the tick's sub-samples below d_s
    flag: jax.Array  # the MPC's FLAG_* bit field
    next_distance: jax.Array  # the MPC's certified lower bound of the distance over the step
    bound: jax.Array  # the stated speed bound of u (alpha u_max, or v_evade when evading)
    ms_speed: jax.Array  # the surgeon tip's mean speed over the tick
    jaw_distance: jax.Array  # instruments as built, jaws included, after the tick (diagnostic)
    fast: jax.Array  # bool, the surgeon exceeded v_bar (this tick or since last >= d_s)
    frame: object  # sims.render.Frame (record_poses) or None


class ClosedLoop:
    """Static description of the loop; ``run`` is the vmapped, jittable entry point.

    Args:
      cfg: :func:`default_config`-shaped ConfigDict.
      model_cfg: EdSkResNet config (``perception="model"``).
      render_cfg: ``configs/saras.py`` render config (its ``dr`` ranges).
    """

    def __init__(self, cfg, model_cfg=None, render_cfg=None):
        if cfg.perception not in PERCEPTION_MODES:
            raise ValueError(f"perception must be one of {PERCEPTION_MODES}")
        self.cfg = cfg
        self.perception = cfg.perception
        self.k = int(cfg.get("control_ticks", 1))
        if self.k < 1 or int(cfg.substeps) % self.k:
            raise ValueError(
                f"control_ticks ({self.k}) must be >= 1 and divide substeps ({cfg.substeps})"
            )
        sub = int(cfg.substeps) // self.k
        if cfg.physics == "mjx":
            self.env = T.make_env(sub)
        elif cfg.physics == "kinematic":
            self.env = KinematicEnv(sub)
        else:
            raise ValueError("physics must be 'mjx' or 'kinematic'")
        self.yield_alpha = float(cfg.get("yield_alpha", 0.0))
        if not 0.0 <= self.yield_alpha <= 1.0:
            raise ValueError("yield_alpha must be in [0, 1] (0: a stopped arm does not move)")
        self.ctrl_dt = float(self.env.ctrl_dt)
        self.frame_dt = self.ctrl_dt * self.k
        self.n_frames = int(round(cfg.episode_s / self.frame_dt))
        self.n_ticks = self.n_frames * self.k
        self.basis = PT.basis(self.n_frames + 1)  # perturbation splines at frames 0..n_frames
        self.sup = SV.SupervisorConfig(ctrl_dt=self.ctrl_dt, **dict(cfg.sup))
        self.v_bar = float(cfg.get("v_bar", 0.0))
        if not self.v_bar >= 0:
            raise ValueError("v_bar must be >= 0 (the surgeon's speed bound, m/s)")
        # Perturbed surgeons (``jspartan falsify``) are capped at v_bar unless this is False.
        self.cap_surgeon = bool(cfg.get("cap_surgeon", True))
        self.mpc = mpc.MPCConfig(
            dt=self.ctrl_dt, v_obstacle=self.v_bar, v_evade=float(cfg.get("v_evade", 0.0)),
            **{k: float(v) if isinstance(v, float) else v for k, v in dict(cfg.mpc).items()},
        )  # fmt: skip
        self.size = int(cfg.image_size)
        self.render_cfg = render_cfg
        self.streamer = None
        if self.perception == "model":
            model = EdSkResNet.from_config(model_cfg, variant="EdSkResNet")
            if tuple(model.image_size) != (self.size, self.size):
                model = model.clone(image_size=(self.size, self.size))
            self.streamer = SarasStreamer(model)

    # -------------------------------------------------------------- perception
    def prepare_variables(self, variables):
        """Folded, cast model variables for ``run`` (None unless ``perception="model"``)."""
        if self.streamer is None:
            return None
        return self.streamer.init(variables, 1).variables

    def _empty_stream(self):
        m, (h, w) = self.streamer.model, self.streamer.model.image_size
        return SarasStreamState(
            variables=None, prev_gray=jnp.zeros((1, h, w)),
            age=jnp.full((1, h, w), m.mhi_window, jnp.int32),
            kin=jnp.zeros((1, m.kin_window, m.kin_dim)),
            feats=jnp.zeros((1, m.seq_len, self.streamer.feature_dim())),
            count=jnp.zeros((1,), jnp.int32),
        )  # fmt: skip

    def _scenes(self):
        return [saras_scene.render_scene(k) for k in range(S.N_ORIENT)]

    def _background(self, params, orient):
        bgs = [sim_render.background(params, self.size, self.size, sc) for sc in self._scenes()]
        return jax.tree_util.tree_map(lambda *x: jnp.stack(x)[orient], *bgs)

    def _perceive(self, carry: Carry, task: Task, true_action, variables, key):
        """(perception state, action, confidence) for the current scene."""
        if self.perception == "oracle":
            return carry.perc, true_action, jnp.ones((), jnp.float32)
        if self.perception == "noisy":
            return _noisy(
                self.cfg.noise, self.sup.t_low, self.frame_dt, carry.perc, true_action, key
            )
        stream, bg = carry.perc
        env = carry.env
        frame = sim_render.Frame(env.ring_pos, env.ring_quat, env.tip, env.grip)
        img = render_frame(frame, task.render, bg, self.size, self.size, self._scenes()[0],
                           jax.random.fold_in(task.render.noise_key, env.tick // self.k))  # fmt: skip
        stream, out = self.streamer.step(stream.replace(variables=variables), img[None],
                                         kinematics(env)[None])  # fmt: skip
        return (stream.replace(variables=None), bg), out["action"][0], out["confidence"][0]

    # -------------------------------------------------------------- episode
    def reset(self, key, variables=None) -> tuple[Carry, Task]:
        """A new episode: task, surgeon, scene and every controller state."""
        k_task, k_user, k_adv, k_render, k_run = jax.random.split(key, 5)
        adv = jax.random.uniform(k_adv) < self.cfg.adversarial
        spec, ring_pos, ring_yaw, _ = T.sample_task(k_task, 0, False, False)
        spec = SOM.make_spec(spec.colour, spec.orient, adv, self.cfg.dawdle_s, spec.show_s)
        user = sample_user(k_user, float(self.cfg.speed_scale))
        env = self.env.reset(ring_pos, ring_yaw)
        render = None
        if self.perception == "noisy":
            perc = (jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32),
                    jnp.ones((), jnp.float32))  # fmt: skip
        elif self.perception == "model":
            sc = self._scenes()[0]
            if self.cfg.randomize_render:
                render = sim_render.sample_render_params(k_render, self.render_cfg.dr, sc)
            else:
                render = sim_render.nominal_render_params(sc)
            perc = (self._empty_stream(), self._background(render, spec.orient))
        else:
            perc = jnp.zeros((), jnp.int32)
        carry = Carry(
            env=env, ms=O.init_surgeon(), sup=SV.init(), mpc=mpc.init(self.mpc, jnp.zeros(4)),
            perc=perc, stage=jnp.zeros((), jnp.int32), grip_cmd=jnp.ones(()),
            success_tick=jnp.asarray(-1, jnp.int32), key=k_run, ms_offset=jnp.zeros(3),
            gate=jnp.zeros(()), action=jnp.zeros((), jnp.int32), conf=jnp.zeros(()),
            a_ms=jnp.zeros(5), fast=jnp.zeros((), bool),
        )  # fmt: skip
        return carry, Task(spec=spec, user=user, render=render)

    def _frame(self, carry: Carry, task: Task, true_action, variables, perturbation, frame, key):
        """What changes once per frame: (perception state, action, confidence, surgeon
        state, surgeon command (5,), offset, gate)."""
        k_perc, k_ms = jax.random.split(key)
        perc, action, conf = self._perceive(carry, task, true_action, variables, k_perc)
        if perturbation is not None:
            row = jnp.asarray(self.basis)[frame]
            conf = jnp.clip(conf + row @ perturbation.conf_knots, 0.0, 1.0)
        if perturbation is None:
            ms, a_ms = O.surgeon_step(task.user, carry.ms, jax.lax.stop_gradient(carry.env),
                                      task.spec, k_ms, self.frame_dt)  # fmt: skip
            a_ms, off, gate = jax.lax.stop_gradient(a_ms), carry.ms_offset, carry.gate
        else:
            ms, a_ms, off, gate = self._perturbed_surgeon(carry, task, perturbation, k_ms, frame)
        return perc, action.astype(jnp.int32), conf.astype(jnp.float32), ms, a_ms, off, gate

    def tick(self, carry: Carry, task: Task, variables=None, params=None, record_poses=False,
             perturbation: PT.Perturbation | None = None, index=None):  # fmt: skip
        """One control tick; returns (carry, TickOut).

        ``perturbation`` (physical units, :mod:`jspartan.perturb`) offsets the
        perceived confidence and the surgeon's tip path; None runs the nominal loop.
        ``index``: the tick number when it is known outside the batch (the episode's
        scan passes it, so that the once-per-frame perception is a real branch under
        ``vmap``); None reads it from the scene.
        """
        key, k_frame = jax.random.split(carry.key)
        env, spec = carry.env, task.spec
        g = SOM.goals(spec, env)
        stage, true_action = true_stage(carry.stage, carry.ms.mode, env, spec, g)
        i = env.tick if index is None else index
        frame_args = (carry, task, true_action, variables, perturbation, i // self.k, k_frame)
        held = (carry.perc, carry.action, carry.conf, carry.ms, carry.a_ms, carry.ms_offset,
                carry.gate)  # fmt: skip
        if self.k == 1:
            new = self._frame(*frame_args)
        else:
            new = jax.lax.cond(i % self.k == 0, lambda: self._frame(*frame_args), lambda: held)
        perc, action, conf, ms, a_ms, ms_offset, gate = new
        # The simulated surgeon confirms the perceived action when asked (no ground truth).
        sup = SV.step(self.sup, carry.sup, action, conf, action)
        stopped = SV.is_stopped(sup.mode)
        tip = env.tip[S.AS_ARM]
        t = env.tick.astype(jnp.float32) * self.ctrl_dt
        goal = SV.goal_of(sup.mode, g, tip, t, float(self.cfg.idle_wiggle))
        holds = env.held[S.AS_ARM] == spec.ring
        grip_cmd = SV.grip_of(sup.mode, carry.grip_cmd, env.grip[S.AS_ARM], holds, tip, g)
        conf_ok = jnp.isfinite(conf) & (conf >= 0.0) & (conf <= 1.0)
        alpha = jnp.where(conf_ok, jnp.clip(conf, 0.0, 1.0), 0.0)
        alpha = jnp.where(stopped, self.yield_alpha, alpha)
        # The surgeon's measured instrument (the certificate's obstacle) and where it will be
        # after this tick if it keeps its measured velocity (the plan keeps its margin from
        # both, so that a surgeon moving into the assistant is anticipated).
        tro_ms, tro_as = jnp.asarray(L.TROCARS[S.MS_ARM]), jnp.asarray(L.TROCARS[S.AS_ARM])
        ms_tip = env.tip[S.MS_ARM, :3]
        ms_next = ms_tip + self.ctrl_dt * env.tip_vel[S.MS_ARM, :3]
        mstate, u, info = mpc.solve(self.mpc, carry.mpc, tip, goal, alpha,
                                    jnp.stack([tro_ms, ms_tip])[None], tro_as, params,
                                    predicted=jnp.stack([tro_ms, ms_next])[None])  # fmt: skip
        a_as = jnp.concatenate([u, grip_cmd[None]])
        new_env = self.env.step(env, jnp.stack([a_ms, a_as]))
        path = self._path_distance(env, new_env)
        ms_speed = mpc.safe_norm(new_env.tip[S.MS_ARM, :3] - ms_tip) / self.ctrl_dt
        # The surgeon model is broken from a tick faster than v_bar until a certified tick
        # whose path keeps d_s again.
        broken = carry.fast | (ms_speed > self.v_bar * (1 + 1e-3) + 1e-6)
        fast = broken & ~(info.feasible & (jnp.min(path) >= self.mpc.d_s))
        env = new_env
        done = delivered(env, spec, SOM.goals(spec, env))
        success_tick = jnp.where((carry.success_tick < 0) & done, env.tick, carry.success_tick)
        success_tick = jnp.where(done, success_tick, -1)  # must still rest there
        frame = (
            sim_render.Frame(env.ring_pos, env.ring_quat, env.tip, env.grip)
            if record_poses
            else None
        )
        out = TickOut(mode=sup.mode, action=action, confidence=conf, true_action=true_action,
                      alpha=alpha, u=u, feasible=info.feasible, distance=jnp.min(path),
                      below_frac=jnp.mean(path < self.mpc.d_s), flag=info.flag,
                      next_distance=info.score, bound=info.bound, ms_speed=ms_speed,
                      jaw_distance=instrument_distance(env.tip, env.grip),
                      fast=broken, frame=frame)  # fmt: skip
        carry = Carry(env=env, ms=ms, sup=sup, mpc=mstate, perc=perc, stage=stage,
                      grip_cmd=grip_cmd, success_tick=success_tick.astype(jnp.int32), key=key,
                      ms_offset=ms_offset, gate=gate, action=action, conf=conf, a_ms=a_ms,
                      fast=fast)  # fmt: skip
        return carry, out

    def _path_distance(self, env0, env1) -> jax.Array:
        """(PATH_SAMPLES,) capsule distance at sub-samples s = 1/n .. 1 of the tick, both
        tips interpolated linearly (the tick integrates a constant velocity)."""
        s = jnp.arange(1, PATH_SAMPLES + 1, dtype=jnp.float32) / PATH_SAMPLES
        tro_ms, tro_as = jnp.asarray(L.TROCARS[S.MS_ARM]), jnp.asarray(L.TROCARS[S.AS_ARM])
        a0, a1 = env0.tip[:, :3], env1.tip[:, :3]

        def at(f):
            tips = a0 + f * (a1 - a0)
            return mpc.own_distance(self.mpc, tro_as, tips[S.AS_ARM],
                                    jnp.stack([tro_ms, tips[S.MS_ARM]])[None])  # fmt: skip

        return jax.vmap(at)(s)

    def _perturbed_surgeon(self, carry: Carry, task: Task, pert: PT.Perturbation, key, frame):
        """The scripted surgeon with its tip path offset: (ms, action, offset, gate).

        The script acts on its intended tip (the actual tip minus the offset, and the
        ring it holds likewise), so it follows its nominal path; the offset is added to
        its velocity, moving toward the spline's value at the next tick no faster than
        the surgeon's own speed, so it stays in the knots' 2 cm ball; with ``cap_surgeon``
        the perturbed surgeon's speed is then capped at v_bar (the surgeon model's class;
        False: the faster class). Gradients flow through the offset only.
        """
        env, spec = carry.env, task.spec
        off = carry.ms_offset
        sg = jax.lax.stop_gradient
        mine = (env.held[S.MS_ARM] == jnp.arange(env.ring_pos.shape[0]))[:, None]
        seen = env.replace(tip=env.tip.at[S.MS_ARM, :3].add(-off),
                           ring_pos=env.ring_pos - jnp.where(mine, off, 0.0))  # fmt: skip
        dt = self.frame_dt
        ms, a_ms = O.surgeon_step(task.user, carry.ms, sg(seen), spec, key, dt)
        a_ms = sg(a_ms)
        rate = dt / PT.GATE_S
        lifted = (carry.ms.mode >= SOM.MS_LIFT).astype(jnp.float32)
        gate = carry.gate + jnp.clip(lifted - carry.gate, -rate, rate)
        target = gate * (jnp.asarray(self.basis)[frame + 1] @ pert.ms_knots)
        v = (target - off) / dt
        cap = sg(task.user.speed)
        v = v * jnp.minimum(1.0, cap / jnp.maximum(mpc.safe_norm(v), 1e-9))
        if self.cap_surgeon:
            total = a_ms[:3] + v
            scale = jnp.minimum(1.0, self.v_bar / jnp.maximum(mpc.safe_norm(total), 1e-9))
            v = total * scale - a_ms[:3]
        a_ms = a_ms.at[:3].add(v)
        return ms, a_ms, off + dt * v, gate

    def episode(self, key, variables=None, params=None, record=False, perturbation=None):
        """One episode: (summary dict of scalars, TickOut trajectory or None)."""
        carry, task = self.reset(key, variables)
        body = functools.partial(self.tick, task=task, variables=variables, params=params,
                                 record_poses=record, perturbation=perturbation)  # fmt: skip
        carry, traj = self.rollout(carry, body)
        summary = self.summarize(carry, traj, task, params)
        return summary, (traj if record else None)

    def rollout(self, carry: Carry, body):
        """``lax.scan`` of ``body(carry, index=i)`` (a partial of :meth:`tick`) over the
        episode's ticks: (carry, TickOut trajectory)."""
        ticks = jnp.arange(self.n_ticks, dtype=jnp.int32)
        return jax.lax.scan(lambda c, i: body(c, index=i), carry, ticks)

    def summarize(self, carry: Carry, traj: TickOut, task: Task, params=None) -> dict:
        """Per-episode scalars (see :mod:`jspartan.loop_cli` for their meaning). Velocity
        violations compare each |u| with the bound the MPC stated for it (alpha u_max of
        the tick's state, yield_alpha u_max when stopped, v_evade when evading)."""
        speed = jnp.linalg.norm(traj.u[:, :3], axis=-1)
        below = traj.distance < self.mpc.d_s
        # A tick below d_s is excused only when the surgeon broke its model (faster than
        # v_bar, on this tick or since the distance was last >= d_s) or the arm was pinned
        # (the MPC could certify no command); every other one is a violation.
        fast = below & traj.fast
        pinned = below & ~traj.fast & ~traj.feasible
        ok = carry.success_tick >= 0
        # The automaton, running, has believed another task state than the scene's for every
        # one of the last M_tol + 1 ticks: a task that moved on within M_tol of the end is
        # the automaton's designed wait for confidence (then UserInput), not a wrong state.
        lag = min(self.sup.m_tol_ticks + 1, self.n_ticks)
        astray = ~SV.is_stopped(traj.mode) & (
            traj.mode != jnp.asarray(SV.STATE_OF_ACTION)[traj.true_action]
        )
        min_d = jnp.min(traj.distance)
        return {
            "success": ok,
            "completion_s": jnp.where(ok, carry.success_tick * self.ctrl_dt, jnp.nan),
            "min_distance_m": min_d,
            "depth_m": jnp.maximum(self.mpc.d_s - min_d, 0.0),
            "velocity_violations": jnp.sum(speed > traj.bound + 1e-6),
            "distance_violations": jnp.sum(below & ~fast & ~pinned),
            "distance_violations_raw": jnp.sum(below),
            "below_d_s_s": jnp.sum(traj.below_frac) * self.ctrl_dt,
            "excused_fast_ticks": jnp.sum(fast),
            "excused_pinned_ticks": jnp.sum(pinned),
            "surgeon_fast_ticks": jnp.sum(traj.ms_speed > self.v_bar * (1 + 1e-3) + 1e-6),
            "surgeon_speed_max": jnp.max(traj.ms_speed),
            "min_distance_jaws_m": jnp.min(traj.jaw_distance),
            "infeasible_ticks": jnp.sum(~traj.feasible),
            "evasion_ticks": jnp.sum((traj.flag & mpc.FLAG_EVADING) > 0),
            "error_events": carry.sup.error_events,
            "user_input_events": carry.sup.user_input_events,
            "adversarial": task.spec.adversarial,
            "orient": task.spec.orient,
            "final_mode": carry.sup.mode,
            "stopped_s": jnp.sum(SV.is_stopped(traj.mode)) * self.ctrl_dt,
            "wrong_final_state": jnp.all(astray[-lag:]),
        }

    def run(self, keys, variables=None, params=None, record=False, perturbations=None):
        """``vmap`` of :meth:`episode` over keys (B, 2) (and ``perturbations``, leading axis B);
        jit it (record is static)."""
        if perturbations is None:
            return jax.vmap(lambda k: self.episode(k, variables, params, record))(keys)
        return jax.vmap(lambda k, p: self.episode(k, variables, params, record, p))(
            keys, perturbations
        )


def _noisy(nc, t_low, dt, perc, true_action, key):
    """Ground truth with bursts of adjacent-action confusion and confidence dips."""
    left, kind, offset, level = perc
    kc, kd, kl, ko, kv, kn, kx, kz = jax.random.split(key, 8)
    idle = left <= 0
    u = jax.random.uniform(kc)
    p_conf, p_dip = nc.confuse_rate * dt, nc.dip_rate * dt
    new_kind = jnp.where(u < p_conf, 1, jnp.where(u < p_conf + p_dip, 2, 0))
    length = jnp.ceil(jax.random.exponential(kl) * nc.burst_s / dt).astype(jnp.int32) + 1
    lo, hi = nc.burst_conf
    kind = jnp.where(idle, new_kind, kind)
    left = jnp.where(idle, jnp.where(new_kind > 0, length, 0), left - 1)
    offset = jnp.where(idle, jnp.where(jax.random.bernoulli(ko), 1, -1), offset)
    level = jnp.where(idle, jax.random.uniform(kv, minval=lo, maxval=hi), level)
    action = jnp.where(kind == 1, jnp.clip(true_action + offset, 0, 7), true_action)
    nom = jax.random.uniform(kn, minval=nc.nominal_conf[0], maxval=nc.nominal_conf[1])
    conf = jnp.where(kind > 0, level, nom)
    drop = jax.random.uniform(kx) < nc.dropout_rate * dt
    conf = jnp.where(drop, jax.random.uniform(kz, maxval=0.9 * t_low), conf)
    kind = jnp.where(left <= 0, 0, kind)
    return (left, kind, offset, level), action.astype(jnp.int32), conf.astype(jnp.float32)
