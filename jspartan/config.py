"""Loading experiment configs: ``configs/<name>.py[:variant]`` plus overrides.

A config spec is either a path to a Python file defining ``get_config(arg)``
(``configs/spartan.py:demo``) or the name of a packaged config
(``spartan:demo``); a path that does not exist is an error, never a silent
fall-back to the packaged copy. Overrides are ``key.path=value`` strings.

This module is the one validation layer for config values, run before any
command writes or computes anything:

* **types** (:func:`parse_value`): a value must have the type of the key it
  replaces, without silent casts: an integer key refuses ``2.7`` and ``True``,
  a boolean key takes only ``True``/``False``, a float key takes any finite
  number, a string key takes the text as written, a tuple key a tuple whose
  items have the type of the current ones;
* **ranges** (:func:`check_values`): every number is finite and positive except
  the keys of :data:`ZERO_OK` (``>= 0``) and :data:`SPECIAL`; keys with a fixed
  set of values (:data:`CHOICES`) must take one of them.

Unknown keys are refused with the closest existing keys as a hint, so a typo never
silently does nothing. Every problem is a :class:`~common.errors.UserError`.
"""

from __future__ import annotations

import ast
import difflib
import hashlib
import importlib
import importlib.util
import math
import os
from collections.abc import Iterator, Sequence

import ml_collections

from common.errors import UserError

PACKAGED = ("spartan", "saras")

# Numbers that may be zero (seeds, counts where 0 means "none" or "all", jitter amplitudes).
ZERO_OK = (
    "seed",
    "train.seed",
    "train.split_seed",
    "train.folds",
    "train.stage1_epochs",
    "train.stage2_epochs",
    "train.warmup_epochs",
    "train.augment_shift",
    "train.ant_weight",
    "train.triplet_weight",
    "train.weight_decay",
    "train.lookahead_s",
    "sim.hold_s",
    "sim.place_miss_scale",
    "sim.pause_scale",
    "sim.episode_spread",
    "sim.phase_spread",
    "sim.pause_pace",
    "sim.novice",
    "model.mhi_threshold",
    "model.num_filters",  # 0: the backbone's own width
    "train.cache_draws",  # 0: frames rendered on the fly
    "train.cache_seed",
    "render.dr",
)
# Keys with their own rule: key -> (test, what the value must be).
SPECIAL = {
    "train.max_steps": (lambda v: v == -1 or v > 0, "-1 (no cap) or a positive integer"),
    "model.dropout": (lambda v: 0 <= v < 1, "in [0, 1)"),
    "sim.bimanual": (lambda v: 0 <= v <= 1, "in [0, 1]"),
    "sim.novice": (lambda v: 0 <= v <= 3, "in [0, 3] (1: the default population)"),
    "model.image_size": (
        lambda v: len(v) == 2 and all(x > 0 for x in v),
        "a (height, width) pair of positive integers",
    ),
}
# Keys with a fixed set of values: key -> the values, or "module:NAME" of the list in the code.
CHOICES = {
    "task": PACKAGED,
    "sim.solver": "sims.env:SOLVER_MODES",
    "sim.physics": "sims.mjc_physics:PHYSICS_MODES",
    "train.renderer": "training.pipeline:RENDERERS",
    "train.split": "jspartan.data.splits:KINDS",
    "model.name": "training.pipeline:ROWS",
    "train.select_on": ("val", "test"),
    "train.variants": "jspartan.models.saras:VARIANTS",
    "model.variant": "jspartan.models.saras:VARIANTS",
    "model.backbone": "jspartan.models.resnet:BACKBONES",
    "model.dtype": ("auto", "float32", "bfloat16", "float16"),
    "model.param_dtype": ("float32", "bfloat16", "float16"),
}
_NOT_LITERAL = object()


# ------------------------------------------------------------------ loading
def _exec_file(path: str):
    spec = importlib.util.spec_from_file_location("jspartan_user_config", path)
    mod = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(mod)
    except SyntaxError as e:
        raise UserError(
            f"config file '{path}' line {e.lineno}: syntax error ({e.msg}): fix the file"
        ) from e
    except UserError:
        raise
    except Exception as e:  # noqa: BLE001 - any error of the user's file is reported as such
        raise UserError(
            f"config file '{path}' fails to load ({type(e).__name__}: {_first_line(e)}): fix the file"
        ) from e
    return mod


def _load_module(name_or_path: str):
    if name_or_path.endswith(".py") or os.sep in name_or_path:
        if not os.path.exists(name_or_path):
            base = os.path.splitext(os.path.basename(name_or_path))[0]
            hint = f", or name the packaged config '{base}'" if base in PACKAGED else ""
            raise UserError(f"config file '{name_or_path}' not found: check the path{hint}")
        if not os.path.isfile(name_or_path):
            raise UserError(f"config '{name_or_path}' is a folder: pass a .py file")
        return _exec_file(name_or_path)
    if name_or_path not in PACKAGED:
        raise UserError(
            f"unknown config '{name_or_path}': pass a file such as configs/spartan.py or a packaged "
            f"name ({', '.join(PACKAGED)})"
        )
    return importlib.import_module(f"configs.{name_or_path}")


def _first_line(e: BaseException) -> str:
    lines = str(e).strip().splitlines()
    return lines[0] if lines else ""


def _get_config(mod, name: str, arg: str | None) -> ml_collections.ConfigDict:
    fn = getattr(mod, "get_config", None)
    if not callable(fn):
        raise UserError(f"config file '{name}' defines no get_config(arg): add one")
    try:
        cfg = fn(arg)
    except UserError:
        raise
    except Exception as e:  # noqa: BLE001 - the user's get_config
        raise UserError(
            f"get_config({arg!r}) of '{name}' failed ({type(e).__name__}: {_first_line(e)}): "
            "fix the config file"
        ) from e
    if not isinstance(cfg, ml_collections.ConfigDict):
        raise UserError(
            f"get_config of '{name}' returned a {type(cfg).__name__}: return an "
            "ml_collections.ConfigDict"
        )
    return cfg


def load_config(
    spec: str, overrides: Sequence[str] = (), task: str | None = None
) -> ml_collections.ConfigDict:
    """Returns the (locked, checked) ConfigDict named by ``spec`` with ``overrides`` applied.

    Args:
      spec: ``path/to/config.py[:variant]`` or ``name[:variant]``.
      overrides: ``key.path=value`` strings.
      task: when given, the config's ``task`` field must equal it.
    """
    if not isinstance(spec, str) or not spec.partition(":")[0]:
        raise UserError(f"config '{spec}' names no file: pass e.g. configs/spartan.py:tiny")
    name, _, arg = spec.partition(":")
    cfg = _get_config(_load_module(name), name, arg or None)
    for item in overrides:
        apply_override(cfg, item)
    if task is not None and cfg.get("task") != task:
        raise UserError(
            f"config '{spec}' is for task '{cfg.get('task')}', not '{task}': pick the matching config"
        )
    check_values(cfg)
    cfg.lock()
    return cfg


# ---------------------------------------------------------------- overrides
def flat_items(cfg, prefix: str = "") -> Iterator[tuple[str, object]]:
    """``(key.path, value)`` of every leaf of ``cfg``."""
    for k, v in cfg.items():
        if isinstance(v, ml_collections.ConfigDict):
            yield from flat_items(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}", v


def _unknown_key(cfg, key: str) -> UserError:
    keys = [k for k, _ in flat_items(cfg)]
    close = difflib.get_close_matches(key, keys, n=3, cutoff=0.6)
    hint = f"did you mean {' or '.join(close)}? " if close else ""
    return UserError(
        f"unknown config key '{key}': {hint}`jspartan show-config CONFIG` lists the keys"
    )


def apply_override(cfg: ml_collections.ConfigDict, item: str) -> None:
    """Applies one ``key.path=value`` to ``cfg`` (an unknown key or a wrong type: UserError)."""
    key, eq, raw = item.partition("=")
    key = key.strip()
    if not eq or not key:
        raise UserError(
            f"override '{item}' is not key=value: write e.g. --set sim.episode_s_max=60"
        )
    node, parts = cfg, key.split(".")
    for p in parts[:-1]:
        if p not in node or not isinstance(node[p], ml_collections.ConfigDict):
            raise _unknown_key(cfg, key)
        node = node[p]
    if parts[-1] not in node:
        raise _unknown_key(cfg, key)
    current = node[parts[-1]]
    if isinstance(current, ml_collections.ConfigDict):
        raise UserError(f"config key '{key}' is a section: set one of its keys, e.g. {key}.<name>")
    value = parse_value(key, raw, current)
    try:
        node[parts[-1]] = value
    except (TypeError, ValueError) as e:
        raise UserError(
            f"--set {key}={raw}: {_first_line(e)}: give a value like {current!r}"
        ) from e


def _literal(raw: str):
    try:
        return ast.literal_eval(raw.strip())
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return _NOT_LITERAL


def _kind(value) -> str:
    if isinstance(value, bool):
        return "True or False"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, (tuple, list)):
        return f"a {type(value).__name__} such as {value!r}"
    return "a value"


def _scalar(key: str, raw: str, lit, current):
    """``lit`` as the type of ``current`` (bool, int, float), or None when it is not one."""
    if isinstance(current, bool):
        if isinstance(lit, bool):
            return lit
        low = raw.strip().lower()
        return {"true": True, "false": False}.get(low)
    if isinstance(current, int):
        return lit if isinstance(lit, int) and not isinstance(lit, bool) else None
    if isinstance(current, float):
        ok = isinstance(lit, (int, float)) and not isinstance(lit, bool)
        return float(lit) if ok else None
    return None


def parse_value(key: str, raw: str, current):
    """The override text ``raw`` as a value of the type of ``current`` (see the module doc)."""
    lit = _literal(raw)
    if isinstance(current, str):
        return lit if isinstance(lit, str) else raw
    if current is None:
        return raw if lit is _NOT_LITERAL else lit
    if isinstance(current, (tuple, list)):
        if not isinstance(lit, (tuple, list)):
            raise UserError(f"--set {key}={raw}: expects {_kind(current)}")
        items = list(lit)
        if current:
            items = [_item(key, raw, x, current[0]) for x in items]
        return type(current)(items)
    value = _scalar(key, raw, lit, current)
    if value is None:
        raise UserError(
            f"--set {key}={raw}: expects {_kind(current)}, e.g. --set {key}={current!r}"
        )
    return value


def _item(key: str, raw: str, x, like):
    if isinstance(like, str):
        if not isinstance(x, str):
            raise UserError(f"--set {key}={raw}: expects a tuple of strings such as ('{like}',)")
        return x
    value = _scalar(key, repr(x), x, like)
    if value is None:
        raise UserError(f"--set {key}={raw}: every item must be {_kind(like)}")
    return value


# ------------------------------------------------------------------- ranges
def _choices(spec) -> tuple:
    if isinstance(spec, str):
        modname, _, attr = spec.partition(":")
        return tuple(getattr(importlib.import_module(modname), attr))
    return tuple(spec)


def _zero_ok(key: str) -> bool:
    return any(key == z or key.startswith(z + ".") for z in ZERO_OK)


def _numbers(value) -> list:
    items = value if isinstance(value, (tuple, list)) else [value]
    return [x for x in items if isinstance(x, (int, float)) and not isinstance(x, bool)]


def _check_key(key: str, value) -> str | None:
    """What is wrong with ``key = value`` (None if nothing)."""
    if key in CHOICES:
        allowed = _choices(CHOICES[key])
        given = value if isinstance(value, (tuple, list)) else (value,)
        bad = [v for v in given if v not in allowed]
        if bad:
            return f"must be one of {', '.join(map(str, allowed))}"
    nums = _numbers(value)
    if any(not math.isfinite(x) for x in nums):
        return "must be finite"
    if key in SPECIAL:
        test, what = SPECIAL[key]
        return None if test(value) else f"must be {what}"
    if _zero_ok(key):
        return None if all(x >= 0 for x in nums) else "must be >= 0"
    return None if all(x > 0 for x in nums) else "must be positive"


def check_values(cfg: ml_collections.ConfigDict) -> None:
    """Checks every value of ``cfg`` against the rules of the module doc (UserError)."""
    for key, value in flat_items(cfg):
        problem = _check_key(key, value)
        if problem:
            raise UserError(f"config key {key}={value!r}: {problem}; fix it with --set {key}=VALUE")


def config_fingerprint(cfg: ml_collections.ConfigDict) -> str:
    """A stable hash of a config, used to refuse mixing outputs of two configs."""
    return hashlib.sha256(cfg.to_json(sort_keys=True).encode()).hexdigest()[:16]
