"""Peg-and-ring environment in the MuJoCo Playground style.

``env = PegRingEnv("spartan", substeps=50)``; ``state = env.reset(ring_pos, ring_yaw)``
(``ring_pos`` (4, 3), ``ring_yaw`` (4,), optional ``tip`` (2, 4)); ``state =
env.step(state, action)``. Both are pure and jittable; batch with ``jax.vmap`` at the
edge. The env object holds only static constants (the MJX model, ids, limits);
:class:`EnvState` is the per-scene state.

Action, shape (2, 5), one row per arm (0 = left, 1 = right):
``(vx, vy, vz, vroll, grip)``: tip Cartesian velocity in m/s, roll rate about
the shaft in rad/s, and the commanded gripper opening in [0, 1] (1 = open).
Velocities are clipped to the env's ``v_max`` / ``roll_max``, NaN entries count as 0,
and the tips stop at the workspace box; the gripper opening moves toward its command at
``grip_rate`` per second. One step is ``substeps`` physics steps of 2 ms.

Grasping is a kinematic attachment: when a gripper closes (its opening falls
below ``GRASP_CLOSE``) with the tip within ``grasp_tol`` of a ring's
centre line, the ring is attached with its current offset and follows the tip
(translation plus the tip's roll about the vertical), its velocity set to the
tip's so that contacts see the motion; when the gripper opens past
``GRASP_OPEN`` the ring is released with that velocity and falls under MJX
physics. A ring held by both arms (a handover) follows the arm that grasped
it first. A non-finite physics step is rejected and ring velocities are capped
(:func:`_guard`). :meth:`PegRingEnv.tick_writes` and :meth:`PegRingEnv.finish_tick`
split a tick around the physics for the MuJoCo C path (:mod:`sims.mjc_physics`).
"""

from __future__ import annotations

import copy
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from common import platforms
from common.errors import UserError
from common.shapes import check_finite, check_shape
from sims import layout as L
from sims import rotations as R
from sims import scene
from sims.solver_unroll import masked_solver
from sims.tool_geometry import GRASP_CLOSE, GRASP_OPEN, ring_axis_distance, tool_poses

# ``reset`` called eagerly (outside jit) would run ``mjx.forward`` op by op: ~45 s on CPU.
# Jitted here it compiles once per model shape; inside an outer jit it is simply inlined.
_forward = jax.jit(mjx.forward)


def full_precision(fn):
    """Traces ``fn`` with float32 matmuls in full precision. XLA:GPU otherwise runs them in
    TF32 on Ampere and later (H100), as MuJoCo Playground's documentation warns: physics
    then differs between GPU generations and from MuJoCo C beyond float32 rounding. No
    effect on CPU."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with jax.default_matmul_precision("highest"):
            return fn(*args, **kwargs)

    return wrapped


SOLVER_MODES = platforms.SOLVER_MODES


def solver_mode(mode: str, what: str = "sim.solver") -> str:
    """The solver mode that config ``sim.solver`` names on this process's platform:
    ``loops`` (MJX's own), ``unrolled`` or ``scanned`` (fixed-length masked loops,
    :mod:`sims.solver_unroll`), or ``auto`` (:func:`common.platforms.solver`: unrolled
    on an accelerator, loops on CPU). ``what`` names the setting in the error for a bad
    ``mode``."""
    return platforms.solver(mode, platforms.current_platform(), what)


N_RINGS = len(L.RING_COLOURS)


@struct.dataclass
class EnvState:
    """One scene.

    Fields:
      data: mjx.Data of the physics.
      tip: (2, 4) tip x, y, z (m) and roll (rad) per arm.
      tip_vel: (2, 4) velocity applied during the last tick.
      grip: (2,) gripper opening in [0, 1].
      held: (2,) int32 ring held by each arm, -1 when none.
      held_off: (2, 3) ring centre minus tip at grasp time (world frame).
      held_quat: (2, 4) ring orientation at grasp time.
      held_roll: (2,) tip roll at grasp time.
      held_since: (2,) int32 tick at which the grasp began.
      tick: () int32 control ticks since reset.
      ring_body: the rings' body ids in the model (static: part of the tree's structure,
        set by :meth:`PegRingEnv.reset`).
    """

    data: mjx.Data
    tip: jax.Array
    tip_vel: jax.Array
    grip: jax.Array
    held: jax.Array
    held_off: jax.Array
    held_quat: jax.Array
    held_roll: jax.Array
    held_since: jax.Array
    tick: jax.Array
    ring_body: tuple[int, ...] = struct.field(pytree_node=False)

    @property
    def ring_pos(self):
        """(4, 3) ring centres."""
        return self.data.xpos[np.asarray(self.ring_body)]

    @property
    def ring_quat(self):
        """(4, 4) ring orientations."""
        return self.data.xquat[np.asarray(self.ring_body)]


MAX_LIN, MAX_ANG = 0.8, 40.0  # m/s, rad/s: above anything the task produces (a 3 cm fall: 0.77 m/s)


# What a step carries to the next one and what is read from a state outside ``mjx.step``
# (``ring_pos``/``ring_quat``: body poses; ring speeds: ``qvel``). Every other field of
# ``mjx.Data`` is recomputed from these (and the inputs: controls, mocap poses) at the start
# of the next ``mjx.step``.
_GUARDED = ("qpos", "qvel", "act", "qacc_warmstart", "time", "xpos", "xquat")


def _guard(old, new):
    """Keeps a step from blowing up: caps ring velocities; rejects a non-finite step.

    MuJoCo C resets a diverged simulation with a warning; in a batch we instead keep the
    previous state of that scene (and the velocity cap makes this rare). Only the fields in
    ``_GUARDED`` are restored: a select over all of ``mjx.Data`` (84 arrays) cost one kernel
    per array each physics step, most of the per-substep work around ``mjx.step`` at the
    dataset's 46 scenes. The rest of a rejected step (contacts, constraint rows, ...) stays
    as it came and is recomputed by the next step (test:
    ``test_a_rejected_step_restores_what_the_next_step_reads``).
    """
    v = new.qvel.reshape(-1, 6)
    lin, ang = v[:, :3], v[:, 3:]
    ln = jnp.linalg.norm(lin, axis=-1, keepdims=True)
    an = jnp.linalg.norm(ang, axis=-1, keepdims=True)
    lin = lin * jnp.minimum(1.0, MAX_LIN / jnp.maximum(ln, 1e-12))
    ang = ang * jnp.minimum(1.0, MAX_ANG / jnp.maximum(an, 1e-12))
    new = new.replace(qvel=jnp.concatenate([lin, ang], 1).reshape(-1))
    ok = jnp.all(jnp.isfinite(new.qpos)) & jnp.all(jnp.isfinite(new.qvel))
    # On a non-finite step keep the previous poses at rest: restarting from zero velocity
    # (no warm start) takes a different contact path, so the scene does not freeze.
    rest = {"qvel": jnp.zeros_like(old.qvel), "qacc_warmstart": jnp.zeros_like(old.qacc_warmstart)}
    return new.replace(
        **{k: jnp.where(ok, getattr(new, k), rest.get(k, getattr(old, k))) for k in _GUARDED}
    )


class PegRingEnv:
    """Static description of the scene plus pure reset/step functions."""

    def __init__(
        self,
        task: str = "spartan",
        substeps: int = 50,
        v_max: float = 0.08,
        roll_max: float = 3.0,
        grip_rate: float = 5.0,
        grasp_tol: float = 0.0035,
        options: dict | None = None,
        solver: str = "loops",
        mj_model: mujoco.MjModel | None = None,
        guard: bool = True,
    ):
        """``options``: ``mjOption`` fields set before the model goes to MJX, e.g.
        ``{"iterations": 2, "ls_iterations": 4}`` (benchmarks; the dataset uses the asset's).
        ``solver``: ``loops`` (MJX's), or its loops traced as fixed-length masked loops,
        ``unrolled`` or ``scanned`` (:mod:`sims.solver_unroll`; resolve ``auto`` with
        :func:`solver_mode`).
        ``mj_model``: a variant of the task's model with the same names (benchmarks).
        ``guard``: False steps without the velocity cap and non-finite restart of
        :func:`_guard` (profiling its cost only: a diverging scene then stays diverged)."""
        self.task = task
        self.guard = guard
        self.mj_model: mujoco.MjModel = mj_model or scene.load_model(task)
        if options:  # a copy: the model of scene.load_model is shared by every env
            self.mj_model = copy.copy(self.mj_model)
        for k, v in (options or {}).items():
            if not hasattr(self.mj_model.opt, k):
                raise UserError(f"unknown MuJoCo option '{k}': use a field of mjOption")
            setattr(self.mj_model.opt, k, type(getattr(self.mj_model.opt, k))(v))
        self.model = mjx.put_model(self.mj_model)
        if solver not in SOLVER_MODES[:3]:
            raise UserError(f"solver={solver!r}: use one of {', '.join(SOLVER_MODES[:3])}")
        self.solver = solver
        self.substeps = substeps
        self.dt = float(self.mj_model.opt.timestep)
        self.ctrl_dt = self.dt * substeps
        self.v_max, self.roll_max = v_max, roll_max
        self.grip_rate, self.grasp_tol = grip_rate, grasp_tol
        ids = scene.Ids(self.mj_model)
        self.ids = ids
        self._qpos0 = jnp.asarray(self.mj_model.qpos0)
        # Static addresses for the per-substep writes (``_carry``, ``_place_tools``).
        self._ring_q = (
            ids.ring_qpos[:, None] + np.arange(7)[None],
            ids.ring_qvel[:, None] + np.arange(6)[None],
        )
        self._rings_first = bool(
            np.array_equal(ids.ring_qpos, 7 * np.arange(N_RINGS))
            and np.array_equal(ids.ring_qvel, 6 * np.arange(N_RINGS))
        )
        self._mocap_ids = np.concatenate([ids.tip_mocap, ids.jaw_mocap[:, 0], ids.jaw_mocap[:, 1]])
        full = np.array_equal(np.sort(self._mocap_ids), np.arange(self.mj_model.nmocap))
        self._mocap_perm = np.argsort(self._mocap_ids) if full else None

    # ----------------------------------------------------------------- reset
    @full_precision
    def reset(self, ring_pos: jax.Array, ring_yaw: jax.Array, tip=None) -> EnvState:
        """A scene with rings at ``ring_pos`` (4, 3), flat, rotated by ``ring_yaw`` (4,).

        ``tip``: (2, 4) arm states (default: home). Wrong shapes are refused at trace time;
        NaN or infinite values are refused in an eager call (under ``jit`` they are not
        checked, and MuJoCo's guard in ``step`` keeps such a scene at rest).
        """
        check_shape("PegRingEnv.reset", "ring_pos", ring_pos, (N_RINGS, 3))
        check_shape("PegRingEnv.reset", "ring_yaw", ring_yaw, (N_RINGS,))
        check_finite("PegRingEnv.reset", "ring_pos", ring_pos)
        check_finite("PegRingEnv.reset", "ring_yaw", ring_yaw)
        if tip is not None:
            check_shape("PegRingEnv.reset", "tip", tip, (2, 4))
            check_finite("PegRingEnv.reset", "tip", tip)
        qpos = self._qpos0
        for i in range(N_RINGS):
            a = int(self.ids.ring_qpos[i])
            qpos = qpos.at[a : a + 3].set(ring_pos[i])
            qpos = qpos.at[a + 3 : a + 7].set(R.yaw(ring_yaw[i]))
        data = mjx.make_data(self.model).replace(qpos=qpos)
        tip = (
            jnp.concatenate([jnp.asarray(L.TIP_HOME), jnp.zeros((2, 1))], 1) if tip is None else tip
        )
        data = self._place_tools(data, tip, jnp.ones(2))
        data = _forward(self.model, data)
        return EnvState(
            data=data,
            tip=tip,
            tip_vel=jnp.zeros((2, 4)),
            grip=jnp.ones(2),
            held=-jnp.ones(2, jnp.int32),
            held_off=jnp.zeros((2, 3)),
            held_quat=jnp.tile(jnp.array([1.0, 0, 0, 0]), (2, 1)),
            held_roll=jnp.zeros(2),
            held_since=jnp.zeros(2, jnp.int32),
            tick=jnp.zeros((), jnp.int32),
            ring_body=tuple(int(b) for b in self.ids.ring_body),
        )

    # ------------------------------------------------------------ tool poses
    @property
    def tools_are_all_mocaps(self) -> bool:
        """The instruments' bodies are every mocap body: :meth:`mocap_poses` is then in
        mocap order (a whole ``mocap_pos`` / ``mocap_quat``)."""
        return self._mocap_perm is not None

    def mocap_poses(self, tip, grip):
        """The instruments' mocap poses from the arm state, in mocap order when the tools
        are every mocap body (else in ``_mocap_ids`` order): (pos (6, 3), quat (6, 4))."""
        q, jaw_q = tool_poses(tip, grip)
        pos = jnp.concatenate([tip[:, :3], tip[:, :3], tip[:, :3]])  # tips, jaws 0, jaws 1
        quat = jnp.concatenate([q, jaw_q[:, 0], jaw_q[:, 1]])
        if self._mocap_perm is not None:
            return pos[self._mocap_perm], quat[self._mocap_perm]
        return pos, quat

    def _place_tools(self, data, tip, grip):
        """Writes the instruments' mocap poses (tip bodies and jaws) from the arm state."""
        pos, quat = self.mocap_poses(tip, grip)
        # One gather into mocap order when these are all the mocap bodies (one fused write
        # per array instead of six scatters), else a scatter.
        if self._mocap_perm is not None:
            return data.replace(mocap_pos=pos, mocap_quat=quat)
        ids = self._mocap_ids
        return data.replace(
            mocap_pos=data.mocap_pos.at[ids].set(pos), mocap_quat=data.mocap_quat.at[ids].set(quat)
        )

    # ------------------------------------------------------------------ step
    def held_poses(self, state, tip, vel):
        """Poses and velocities of the held rings from the tips, all rings at once:
        (held (4,) bool, qpos (4, 7), qvel (4, 6)); rows of rings not held are unused.
        A ring held by both arms follows the arm that grasped it first."""
        by = state.held[None, :] == jnp.arange(N_RINGS)[:, None]  # (rings, arms)
        since = jnp.where(by, state.held_since[None, :], jnp.iinfo(jnp.int32).max)
        arm = jnp.argmin(since, axis=1)  # (rings,)
        held = jnp.any(by, axis=1)
        dyaw = R.yaw(tip[arm, 3] - state.held_roll[arm])  # (rings, 4)
        rq = R.quat_mul(dyaw, state.held_quat[arm])
        pos = tip[arm, :3] + R.rotate(dyaw, state.held_off[arm])
        lin = vel[arm, :3]
        ang = jnp.array([0.0, 0.0, 1.0]) * vel[arm, 3:4]
        return held, jnp.concatenate([pos, rq], 1), jnp.concatenate([lin, ang], 1)

    def _carry(self, state: EnvState, data, tip, vel):
        """Writes held rings' poses and velocities from the tips (all rings at once)."""
        held, hq, hv = self.held_poses(state, tip, vel)
        qp, qv = self._ring_q  # (rings, 7), (rings, 6) static addresses
        ring_qpos = jnp.where(held[:, None], hq, data.qpos[qp])
        ring_qvel = jnp.where(held[:, None], hv, data.qvel[qv])
        if self._rings_first:  # the rings' free joints lead qpos and qvel: one fused write
            n = N_RINGS
            qpos = jnp.concatenate([ring_qpos.reshape(-1), data.qpos[7 * n :]])
            qvel = jnp.concatenate([ring_qvel.reshape(-1), data.qvel[6 * n :]])
        else:
            qpos = data.qpos.at[qp].set(ring_qpos)
            qvel = data.qvel.at[qv].set(ring_qvel)
        return data.replace(qpos=qpos, qvel=qvel)

    @full_precision
    def physics_step(self, data):
        """One ``mjx.step`` (solver loops masked if the env asks for it)."""
        if self.solver == "loops":
            return mjx.step(self.model, data)

        with masked_solver(self.mj_model.opt.iterations, self.solver):
            return mjx.step(self.model, data)

    def _command(self, action):
        """The clipped tick command: (velocity (2, 4), grip command (2,)).

        ``action`` (2, 5) is refused at trace time otherwise; NaN entries count as 0.
        """
        check_shape("PegRingEnv.step", "action", action, (2, 5))
        action = jnp.nan_to_num(action)
        v = jnp.clip(action[:, :3], -self.v_max, self.v_max)
        w = jnp.clip(action[:, 3:4], -self.roll_max, self.roll_max)
        return jnp.concatenate([v, w], 1), jnp.clip(action[:, 4], 0.0, 1.0)

    def _move_tools(self, tip, grip, vel, grip_cmd):
        """One physics substep of the arms: (tip, grip, effective velocity (2, 4)); the tips
        stop at the workspace box."""
        lo, hi = jnp.asarray(L.WORKSPACE_LO), jnp.asarray(L.WORKSPACE_HI)
        new_xyz = jnp.clip(tip[:, :3] + self.dt * vel[:, :3], lo, hi)
        eff = jnp.concatenate([(new_xyz - tip[:, :3]) / self.dt, vel[:, 3:]], 1)
        tip = jnp.concatenate([new_xyz, tip[:, 3:] + self.dt * vel[:, 3:]], 1)
        dg = jnp.clip(grip_cmd - grip, -self.grip_rate * self.dt, self.grip_rate * self.dt)
        return tip, grip + dg, eff

    @full_precision
    def tick_writes(self, state, action):
        """What a control tick writes into the physics before each of its substeps, without
        stepping it (the MuJoCo C path, :mod:`sims.mjc_physics`): per substep (leading axis
        ``substeps``) the mocap poses ``mocap_pos`` (S, 6, 3), ``mocap_quat`` (S, 6, 4), and
        the held rings' ``ring_qpos`` (S, 4, 7), ``ring_qvel`` (S, 4, 6) with the mask
        ``held`` (4,); plus the arms after the tick: ``tip``, ``grip``, ``vel``. ``state``
        needs the arm fields of :class:`EnvState` only."""
        vel, grip_cmd = self._command(action)

        def substep(carry, _):
            tip, grip = carry
            tip, grip, eff = self._move_tools(tip, grip, vel, grip_cmd)
            pos, quat = self.mocap_poses(tip, grip)
            _, hq, hv = self.held_poses(state, tip, eff)
            return (tip, grip), (pos, quat, hq, hv)

        (tip, grip), (pos, quat, hq, hv) = jax.lax.scan(
            substep, (state.tip, state.grip), None, length=self.substeps
        )
        held = jnp.any(state.held[None, :] == jnp.arange(N_RINGS)[:, None], axis=1)
        return dict(
            mocap_pos=pos,
            mocap_quat=quat,
            ring_qpos=hq,
            ring_qvel=hv,
            held=held,
            tip=tip,
            grip=grip,
            vel=vel,
        )

    def finish_tick(self, state, tip, grip, vel):
        """The state after a tick's physics (whose ring poses ``state`` already holds): the
        arms, then grasps started and ended on this tick. Any state type with the fields
        of :class:`EnvState` that the grasp rule reads (both physics paths)."""
        closing = (state.grip >= GRASP_CLOSE) & (grip < GRASP_CLOSE)
        state = state.replace(tip=tip, tip_vel=vel, grip=grip)
        return self._update_grasps(state, closing)

    @full_precision
    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Advances one control tick (``substeps`` physics steps)."""
        vel, grip_cmd = self._command(action)

        def substep(carry, _):
            data, tip, grip = carry
            tip, grip, eff = self._move_tools(tip, grip, vel, grip_cmd)
            data = self._place_tools(data, tip, grip)
            data = self._carry(state, data, tip, eff)
            new = self.physics_step(data)
            data = _guard(data, new) if self.guard else new
            return (data, tip, grip), None

        (data, tip, grip), _ = jax.lax.scan(
            substep, (state.data, state.tip, state.grip), None, length=self.substeps
        )
        return self.finish_tick(state.replace(data=data), tip, grip, vel)

    def _update_grasps(self, state, closing):
        ring_pos, ring_quat = state.ring_pos, state.ring_quat
        dist = ring_axis_distance(state.tip[:, :3], ring_pos, ring_quat)  # (2, 4)
        nearest = jnp.argmin(dist, -1)
        near_ok = jnp.take_along_axis(dist, nearest[:, None], 1)[:, 0] < self.grasp_tol
        # A grasp starts only on the tick the jaws close past GRASP_CLOSE: a gripper
        # closed in the air and then moved onto a ring does not grab it.
        start = (state.held < 0) & closing & near_ok
        release = (state.held >= 0) & (state.grip > GRASP_OPEN)
        held = jnp.where(start, nearest, jnp.where(release, -1, state.held))
        off = ring_pos[nearest] - state.tip[:, :3]
        return state.replace(
            held=held.astype(jnp.int32),
            held_off=jnp.where(start[:, None], off, state.held_off),
            held_quat=jnp.where(start[:, None], ring_quat[nearest], state.held_quat),
            held_roll=jnp.where(start, state.tip[:, 3], state.held_roll),
            held_since=jnp.where(start, state.tick + 1, state.held_since),
            tick=state.tick + 1,
        )
