"""The SARAS supervisory controller: a hybrid automaton over (action, confidence).

Section IV of the SARAS paper (Fig. 4). Each control tick the action
segmentation gives the current action ``A`` (0..7 = A01..A08) and its
confidence ``alpha`` (the softmax maximum); the automaton turns them into the
assistant's task state, from which :func:`goal_of` gives the MPC its goal
``x_g`` and the gripper command. Autonomous states and their triggers:

========== ================ =============================================
state      entered on       assistant (AS) behaviour
========== ================ =============================================
Idle       start            stays home (a small wiggle: section VI-C)
GoToRing   A04 (conf.)      moves to its grasp point on the ring's rim
Grasp      A05 (conf.)      closes the gripper on the rim (retries a miss)
GoToTarget A06 (conf.)      carries the ring above the square of its colour
Release    A07 (conf.)      lowers the ring and opens the gripper
End        A08 (conf.)      lifts off and goes home
========== ================ =============================================

A transition fires only when ``alpha >= T_h`` and ``A`` is the next state's
trigger (the task knowledge is a fixed sequence). From every state:

* **Error** when ``alpha < T_l`` or is not a confidence (NaN, +inf, -inf or outside
  [0, 1]): below the random-choice level 1/8 a softmax over 8 actions cannot go, so
  this flags a system failure;
* **UserInput** when ``T_l <= alpha < T_h`` for more than ``M_tol``
  consecutive ticks: the classification is stuck in uncertainty.

In Error and UserInput the arm holds its position (it moves only to evade the
surgeon: :mod:`mpc.solver`). The simulated surgeon answers after
``user_delay_s``, once the perception gives a valid reading again (confidence
>= T_l): they confirm the action the caller passes as ``surgeon_action`` (the
closed loop passes the perceived one, so no ground truth enters the loop) and the
automaton resumes in that action's state (possibly an earlier one, e.g. after a
slipped ring); with ``error_resume=False`` Error is final. Every entry into Error
and UserInput is counted.

``M_tol`` is calibrated on the grasping action (paper: "calibrated on the
time-steps required to complete the grasping action"): :data:`M_TOL_S` is the
median A05 duration of the scripted SARAS recordings (``configs/saras.py``,
15 recordings; :func:`calibrate_m_tol` recomputes it from a dataset).

Everything is pure and jittable; write for one episode, vmap at the edge.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from sims import saras_operator_modes as SOM

__all__ = [
    "IDLE",
    "GO_TO_RING",
    "GRASP",
    "GO_TO_TARGET",
    "RELEASE",
    "END",
    "ERROR",
    "USER_INPUT",
    "STATE_NAMES",
    "STATE_OF_ACTION",
    "M_TOL_S",
    "SupervisorConfig",
    "SupervisorState",
    "init",
    "step",
    "is_stopped",
    "goal_of",
    "grip_of",
    "calibrate_m_tol",
]

IDLE, GO_TO_RING, GRASP, GO_TO_TARGET, RELEASE, END, ERROR, USER_INPUT = range(8)
STATE_NAMES = ("Idle", "GoToRing", "Grasp", "GoToTarget", "Release", "End", "Error", "UserInput")
# The autonomous state in which each action is executed (A01-A03 are the surgeon's).
STATE_OF_ACTION = np.array([IDLE, IDLE, IDLE, GO_TO_RING, GRASP, GO_TO_TARGET, RELEASE, END])
# Median A05 duration (s) of the 15 scripted recordings of configs/saras.py:default
# (scripted MS and AS, kinematic proxy physics; see calibrate_m_tol).
M_TOL_S = 1.2


@struct.dataclass
class SupervisorConfig:
    """Static thresholds (no array leaves; hashable).

    Attributes:
      t_low: T_l, below it the perception has failed (Error).
      t_high: T_h, minimum confidence for a transition.
      m_tol_s: M_tol [s], longest stay with T_l <= alpha < T_h before UserInput.
      user_delay_s: time the simulated surgeon takes to answer Error/UserInput.
      error_resume: the surgeon also answers Error (False: Error is final).
      ctrl_dt: control tick [s].
    """

    t_low: float = struct.field(pytree_node=False, default=1.0 / 8.0)
    t_high: float = struct.field(pytree_node=False, default=0.85)
    m_tol_s: float = struct.field(pytree_node=False, default=M_TOL_S)
    user_delay_s: float = struct.field(pytree_node=False, default=2.0)
    error_resume: bool = struct.field(pytree_node=False, default=True)
    ctrl_dt: float = struct.field(pytree_node=False, default=0.1)

    @property
    def m_tol_ticks(self) -> int:
        return int(round(self.m_tol_s / self.ctrl_dt))

    @property
    def delay_ticks(self) -> int:
        return max(int(round(self.user_delay_s / self.ctrl_dt)), 1)


@struct.dataclass
class SupervisorState:
    """Automaton state (int32 scalars).

    Attributes:
      mode: current state (``IDLE`` .. ``USER_INPUT``).
      uncertain: consecutive ticks with T_l <= alpha < T_h.
      wait: ticks left until the surgeon answers (Error/UserInput).
      error_events, user_input_events: entries into Error / UserInput so far.
      answers: surgeon answers so far.
    """

    mode: jax.Array
    uncertain: jax.Array
    wait: jax.Array
    error_events: jax.Array
    user_input_events: jax.Array
    answers: jax.Array


def init() -> SupervisorState:
    z = jnp.zeros((), jnp.int32)
    return SupervisorState(mode=z, uncertain=z, wait=z, error_events=z, user_input_events=z,
                           answers=z)  # fmt: skip


def is_stopped(mode: jax.Array) -> jax.Array:
    """True in Error and UserInput (the arm holds; it moves only to evade)."""
    return mode >= ERROR


def step(
    config: SupervisorConfig,
    state: SupervisorState,
    action: jax.Array,
    confidence: jax.Array,
    surgeon_action: jax.Array,
) -> SupervisorState:
    """One tick of the automaton.

    Args:
      config: thresholds.
      state: current state.
      action: () int, perceived action 0..7.
      confidence: () float, its confidence alpha (NaN, +-inf and values outside [0, 1]
        count as a failure).
      surgeon_action: () int, the action the surgeon confirms when asked.
    Returns:
      the next state.
    """
    mode = state.mode
    a = jnp.asarray(action, jnp.int32)
    alpha = jnp.asarray(confidence, jnp.float32)
    valid = jnp.isfinite(alpha) & (alpha >= 0.0) & (alpha <= 1.0)
    low = ~(valid & (alpha >= config.t_low))
    band = ~low & (alpha < config.t_high)
    uncertain = jnp.where(band, state.uncertain + 1, 0).astype(jnp.int32)
    auto = ~is_stopped(mode)

    # Autonomous: advance on the next state's trigger (state s -> s + 1 on action s + 3).
    fire = auto & ~low & (alpha >= config.t_high) & (mode <= RELEASE) & (a == mode + 3)
    nxt = jnp.where(fire, mode + 1, mode)

    # Stopped: the surgeon's answer after the delay sets the state of their action.
    wait = jnp.where(is_stopped(mode), state.wait - 1, 0)
    can_answer = (mode == USER_INPUT) | ((mode == ERROR) & config.error_resume)
    answer = is_stopped(mode) & (wait <= 0) & can_answer & ~low
    resumed = jnp.asarray(STATE_OF_ACTION, jnp.int32)[jnp.clip(surgeon_action, 0, 7)]
    nxt = jnp.where(answer, resumed, nxt)
    uncertain = jnp.where(answer, 0, uncertain)

    # Safeguards, from every state (Error first: it also preempts a pending answer).
    to_error = low & (mode != ERROR)
    to_ui = ~low & auto & (uncertain > config.m_tol_ticks)
    nxt = jnp.where(to_ui, USER_INPUT, nxt)
    nxt = jnp.where(to_error, ERROR, nxt)
    entered_stop = to_error | to_ui
    wait = jnp.where(entered_stop, config.delay_ticks, wait)
    return SupervisorState(
        mode=nxt.astype(jnp.int32),
        uncertain=jnp.where(entered_stop, 0, uncertain).astype(jnp.int32),
        wait=wait.astype(jnp.int32),
        error_events=state.error_events + to_error.astype(jnp.int32),
        user_input_events=state.user_input_events + to_ui.astype(jnp.int32),
        answers=state.answers + (answer & ~to_error).astype(jnp.int32),
    )


def goal_of(mode: jax.Array, goals, tip: jax.Array, t: jax.Array, wiggle: float = 0.002):
    """Goal (4,) [x, y, z, roll] of the assistant's tip in state ``mode``.

    Args:
      mode: () supervisor state.
      goals: :class:`sims.saras_operators.Goals` of the current scene.
      tip: (4,) the assistant's tip (x, y, z, roll).
      t: () time [s] (Idle wiggle).
      wiggle: Idle wiggle amplitude [m]: the paper keeps the arm in slight motion
        while Idle so that the perception sees the scene as in teleoperated data.
    Returns:
      (4,) goal; in Error/UserInput the current tip (the arm stops anyway).
    """
    sg = jax.lax.stop_gradient(tip)  # switching tests carry no gradient
    dz = jnp.array([0.0, 0.0, SOM.CARRY_Z - SOM.DROP_Z])
    carry = goals.target_tip + dz
    near_xy = jnp.linalg.norm(sg[:2] - jax.lax.stop_gradient(goals.target_tip[:2])) < 0.003
    lift = jnp.concatenate([tip[:2], jnp.full((1,), 0.045)])
    wig = wiggle * jnp.array([jnp.sin(2.0 * t), jnp.sin(1.3 * t), 0.0])
    xyz = jnp.stack([
        goals.home + wig,  # IDLE
        goals.grasp,  # GO_TO_RING
        goals.grasp,  # GRASP
        carry,  # GO_TO_TARGET
        jnp.where(near_xy, goals.target_tip, carry),  # RELEASE: over the square, then down
        jnp.where(tip[2] < 0.03, lift, goals.home),  # END: lift off, then home
        tip[:3],  # ERROR
        tip[:3],  # USER_INPUT
    ])[mode]  # fmt: skip
    return jnp.concatenate([xyz, tip[3:4]])


def grip_of(mode, prev_cmd, grip, holding, tip, goals, near: float = 0.002):
    """Gripper command in [0, 1] (1 = open) in state ``mode``.

    Grasp closes when the tip is within ``near`` of the grasp point and reopens
    after a miss (closed but holding nothing), then tries again; Release opens
    once the ring is at its release point; stopped states keep ``prev_cmd``.
    """
    tip, goals = jax.lax.stop_gradient((tip, goals))  # thresholds: no gradient
    at_grasp = jnp.linalg.norm(tip[:3] - goals.grasp) < near
    closed, opened = grip < 0.08, grip > 0.92
    grasp_cmd = jnp.where(
        holding, 0.0,
        jnp.where((prev_cmd < 0.5) & closed, 1.0,  # a miss: open again
                  jnp.where((prev_cmd > 0.5) & opened & at_grasp, 0.0, prev_cmd)))  # fmt: skip
    at_target = jnp.linalg.norm(tip[:3] - goals.target_tip) < near
    release_cmd = jnp.where(at_target | (prev_cmd > 0.5), 1.0, 0.0)
    return jnp.stack([
        1.0, 1.0, grasp_cmd, 0.0, release_cmd, 1.0, prev_cmd, prev_cmd
    ])[mode].astype(jnp.float32)  # fmt: skip


def calibrate_m_tol(actions: list, fps: float = 10.0, grasp_action: int = 4) -> float:
    """Median duration [s] of the grasping action (A05) over recordings' label streams."""
    durs = []
    for act in actions:
        act = np.asarray(act)
        n = int(np.sum(act == grasp_action))
        if n:
            durs.append(n / fps)
    if not durs:
        raise ValueError("no recording contains the grasping action")
    return float(np.median(durs))
