"""Scenario files: one closed-loop episode, replayable, as ``jspartan falsify`` saves them.

A scenario is a small JSON file::

    {"format": 1, "kind": "jspartan-scenario",
     "seed": 0, "episode": 17,                 # loop key = fold_in(PRNGKey(seed), episode)
     "loop": {"perception": "noisy", "physics": "kinematic", "episode_s": 20.0,
              "adversarial": 1.0, "yield_alpha": 0.0},
     "perturbation": {"ms_knots_m": [[x, y, z] x 8], "conf_knots": [8 values]},
     "finding": "distance", "found_by": "gradient",
     "expected": {"min_distance_m": ..., ...}}  # the summary when it was saved

``jspartan closed-loop --scenario FILE`` rebuilds the loop from ``loop``, runs the
episode with :func:`jspartan.falsify.replayer` and compares its summary with
``expected`` bit for bit (same machine and jax version).
"""

from __future__ import annotations

import json

import numpy as np

from common.errors import UserError
from jspartan import files
from jspartan import perturb as PT

__all__ = ["FORMAT", "EXPECTED_KEYS", "MODEL_KEYS", "make", "write", "read", "summary_values"]

FORMAT = 1
KIND = "jspartan-scenario"
LOOP_KEYS = ("perception", "physics", "episode_s", "adversarial", "yield_alpha")
# ``model`` (model mode's network) and ``surgeon`` (``jspartan.falsify.SURGEONS``, default
# "within") are written when set.
OPTIONAL_LOOP_KEYS = ("model", "surgeon")
PERCEPTIONS = ("oracle", "noisy", "model")
# What a model-mode scenario records of its network (``jspartan.loop_cli.model_source``).
MODEL_KEYS = ("weights", "config", "image_size", "seed", "sha256")
EXPECTED_KEYS = (
    "min_distance_m", "velocity_violations", "distance_violations", "distance_violations_raw",
    "infeasible_ticks", "error_events", "user_input_events", "final_mode", "stopped_s",
    "wrong_final_state", "success", "completion_s",
)  # fmt: skip


def summary_values(summary: dict) -> dict:
    """The JSON-exact scalars of an episode summary (floats as float32 -> float, NaN as None)."""
    out = {}
    for k in EXPECTED_KEYS:
        v = np.asarray(summary[k]).item()
        if isinstance(v, float) and not np.isfinite(v):
            v = None
        out[k] = v
    return out


def make(seed: int, episode: int, loop: dict, pert: PT.Perturbation, summary: dict,
         finding: str, found_by: str) -> dict:  # fmt: skip
    """The scenario dict of one episode."""
    return {
        "format": FORMAT, "kind": KIND, "seed": int(seed), "episode": int(episode),
        "loop": {k: loop[k] for k in LOOP_KEYS + tuple(k for k in OPTIONAL_LOOP_KEYS if k in loop)},
        "perturbation": PT.to_dict(pert),
        "finding": finding, "found_by": found_by, "expected": summary_values(summary),
    }  # fmt: skip


def write(path: str, scenario: dict) -> None:
    files.atomic_write_bytes(path, (json.dumps(scenario, indent=1) + "\n").encode())


def read(path: str, option: str = "--scenario") -> tuple[dict, PT.Perturbation]:
    """(scenario dict, Perturbation); a UserError naming the file and the problem otherwise."""
    files.check_input_file(path, option)
    try:
        with open(path, "rb") as f:
            d = json.loads(f.read().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(
            f"{option} '{path}' is not JSON ({e}): pass a file saved by `jspartan falsify`"
        ) from None
    if not isinstance(d, dict) or d.get("kind") != KIND:
        raise UserError(
            f"{option} '{path}' is not a scenario file: pass a file saved by `jspartan falsify`"
        )
    if d.get("format") != FORMAT:
        raise UserError(f"{option} '{path}' has format {d.get('format')!r}, this jspartan reads {FORMAT}: "
                        "save it again with this version's `jspartan falsify`")  # fmt: skip
    try:
        loop = d["loop"]
        if loop["perception"] not in PERCEPTIONS or loop["physics"] not in ("kinematic", "mjx"):
            raise ValueError("unknown perception or physics")
        if not (float(loop["episode_s"]) > 0 and 0 <= float(loop["adversarial"]) <= 1
                and 0 <= float(loop["yield_alpha"]) <= 1):  # fmt: skip
            raise ValueError("episode_s, adversarial or yield_alpha out of range")
        if loop.get("surgeon", "within") not in ("within", "fast"):
            raise ValueError("surgeon must be 'within' or 'fast'")
        if loop["perception"] == "model":
            m = loop["model"]
            if not isinstance(m, dict) or any(k not in m for k in MODEL_KEYS):
                raise ValueError(f"a model-mode loop needs model {{{', '.join(MODEL_KEYS)}}}")
        for k in ("seed", "episode"):
            if not isinstance(d[k], int) or d[k] < 0:
                raise ValueError(f"{k} must be a non-negative integer")
        pert = PT.from_dict(d["perturbation"])
        if not isinstance(d["expected"], dict):
            raise ValueError("expected must be an object")
    except (KeyError, TypeError, ValueError) as e:
        what = f"missing {e}" if isinstance(e, KeyError) else str(e)
        raise UserError(
            f"{option} '{path}': {what}: pass a file saved by `jspartan falsify`"
        ) from None
    return d, pert
