"""Dataset complexity: how predictable a single arm's action is from the phase.

The SPARTAN paper argues its benchmark is hard because a phase does not
pin down the action: the same phase is solved in many ways and with both
arms. These figures quantify that for a labelled dataset. Inputs are, per
episode, the phase of every frame and each arm's action id (one id per
<verb, target> pair, say), with ``null_action`` marking an idle arm.

Definitions (all counts pooled over every frame of every episode):

* An **arm-frame** is one arm at one frame; it is *active* when its action
  is not ``null_action``. Each frame gives two arm-frames (left, right),
  pooled together: "single-arm action" means either arm's.
* ``cond_entropy_bits`` = H(A | P) = sum_p P(p) H(A | P = p) in bits, over
  active arm-frames, with the empirical joint distribution of phase P and
  action A.
* ``top1_coverage``: share of active arm-frames whose action is the most
  frequent action of their phase (ties: the smallest action id), i.e. the
  accuracy of the best phase-only action predictor.
* ``phase_jaccard``: mean Jaccard similarity |V_p n V_q| / |V_p u V_q|
  over unordered pairs of distinct phases p < q, where V_p is the set of
  actions seen active in phase p; only phases with a non-empty V_p count
  (NaN when fewer than two such phases).
* ``joint_states``: number of distinct (left action, right action) pairs
  over all frames, idle included (an arm idling is part of the joint state).
* ``both_active_frac``: share of frames where both arms are active.

Extra keys: ``action_entropy_bits`` (H(A) over active arm-frames, so the
mutual information is its difference with ``cond_entropy_bits``),
``n_actions`` (distinct active actions), ``n_frames``.
"""

from __future__ import annotations

import numpy as np

from jspartan.metrics import _checks as C


def _entropy_bits(counts: np.ndarray) -> float:
    c = counts[counts > 0].astype(np.float64)
    if c.size == 0:
        return 0.0
    q = c / c.sum()
    return float(-(q * np.log2(q)).sum())


def complexity(
    phases: list[np.ndarray],
    left_actions: list[np.ndarray],
    right_actions: list[np.ndarray],
    null_action: int,
) -> dict:
    """Action-level complexity figures of a dataset (see module docstring).

    Args:
      phases: per episode, (T_e,) int phase per frame.
      left_actions: per episode, (T_e,) int left-arm action id per frame.
      right_actions: per episode, (T_e,) int right-arm action id per frame.
      null_action: the id meaning "idle".

    Returns:
      dict with ``cond_entropy_bits``, ``top1_coverage``, ``phase_jaccard``,
      ``joint_states``, ``both_active_frac`` and the extras listed above.
    """
    names = ("phases", "left_actions", "right_actions")
    lists = (phases, left_actions, right_actions)
    for name, lst in zip(names, lists):
        if not isinstance(lst, list | tuple) or len(lst) == 0:
            C.fail(name, "must be a non-empty list with one array per episode")
    if not len(phases) == len(left_actions) == len(right_actions):
        C.fail("right_actions", "phases, left_actions and right_actions need the same episodes")
    ph, le, ri = [], [], []
    for e in range(len(phases)):
        p = C.as_labels(phases[e], f"phases[{e}]")
        lft = C.as_labels(left_actions[e], f"left_actions[{e}]")
        rgt = C.as_labels(right_actions[e], f"right_actions[{e}]")
        C.same_len(f"phases[{e}]", p, f"left_actions[{e}]", lft)
        C.same_len(f"phases[{e}]", p, f"right_actions[{e}]", rgt)
        ph.append(p), le.append(lft), ri.append(rgt)
    p, lft, rgt = np.concatenate(ph), np.concatenate(le), np.concatenate(ri)
    if p.min() < 0:
        C.fail("phases", "phase ids must be >= 0")

    # Arm-frames of both arms, active ones only.
    arm_p = np.concatenate([p, p])
    arm_a = np.concatenate([lft, rgt])
    act = arm_a != null_action
    ap, aa = arm_p[act], arm_a[act]
    acts, a_idx = np.unique(aa, return_inverse=True)
    phs, p_idx = np.unique(ap, return_inverse=True)
    joint = np.zeros((len(phs), len(acts)), np.int64)
    np.add.at(joint, (p_idx, a_idx), 1)

    n_active = int(act.sum())
    if n_active:
        per_phase = joint.sum(axis=1)
        cond_h = sum(n / n_active * _entropy_bits(row) for n, row in zip(per_phase, joint))
        top1 = float(joint.max(axis=1).sum() / n_active)
    else:
        cond_h, top1 = 0.0, float("nan")

    vocab = joint > 0
    pairs = [
        (vocab[i] & vocab[j]).sum() / (vocab[i] | vocab[j]).sum()
        for i in range(len(phs))
        for j in range(i + 1, len(phs))
    ]
    jac = float(np.mean(pairs)) if pairs else float("nan")

    pair_ids = np.unique(np.stack([lft, rgt], axis=1), axis=0)
    return {
        "cond_entropy_bits": float(cond_h),
        "top1_coverage": top1,
        "phase_jaccard": jac,
        "joint_states": int(len(pair_ids)),
        "both_active_frac": float(np.mean((lft != null_action) & (rgt != null_action))),
        "action_entropy_bits": _entropy_bits(joint.sum(axis=0)),
        "n_actions": int(len(acts)),
        "n_frames": int(len(p)),
    }
