"""Loading experiment configs: ``configs/<name>.py[:variant]`` plus overrides.

A config spec is either a path to a Python file defining ``get_config(arg)``
(``configs/spartan.py:demo``) or the name of a packaged config
(``spartan:demo``). Overrides are ``key.path=value`` strings whose value is
parsed as a Python literal when possible. Unknown keys raise
:class:`~jspartan.errors.UserError`, so a typo never silently does nothing.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import os
from collections.abc import Sequence

import ml_collections

from jspartan.errors import UserError


def _load_module(name_or_path: str):
    if name_or_path.endswith(".py") or os.sep in name_or_path:
        if not os.path.exists(name_or_path):
            # Fall back to the packaged copy (configs/ is installed as a package).
            base = os.path.splitext(os.path.basename(name_or_path))[0]
            return _load_module(base)
        spec = importlib.util.spec_from_file_location("jspartan_user_config", name_or_path)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod
    try:
        return importlib.import_module(f"configs.{name_or_path}")
    except ModuleNotFoundError as e:
        raise UserError(
            f"unknown config '{name_or_path}': pass a file such as configs/spartan.py or a packaged "
            "name (spartan, saras)"
        ) from e


def load_config(
    spec: str, overrides: Sequence[str] = (), task: str | None = None
) -> ml_collections.ConfigDict:
    """Returns the (locked) ConfigDict named by ``spec`` with ``overrides`` applied.

    Args:
      spec: ``path/to/config.py[:variant]`` or ``name[:variant]``.
      overrides: ``key.path=value`` strings.
      task: when given, the config's ``task`` field must equal it.
    """
    name, _, arg = spec.partition(":")
    mod = _load_module(name)
    if not hasattr(mod, "get_config"):
        raise UserError(f"config file '{name}' defines no get_config(arg): add one")
    cfg = mod.get_config(arg or None)
    for item in overrides:
        key, eq, raw = item.partition("=")
        if not eq:
            raise UserError(
                f"override '{item}' is not key=value: write e.g. --set sim.episode_s=60"
            )
        try:
            value = ast.literal_eval(raw)
        except (ValueError, SyntaxError):
            value = raw
        node = cfg
        parts = key.split(".")
        for p in parts[:-1]:
            if p not in node:
                raise UserError(
                    f"unknown config key '{key}': see `jspartan show-config` for the keys"
                )
            node = node[p]
        if parts[-1] not in node:
            raise UserError(f"unknown config key '{key}': see `jspartan show-config` for the keys")
        try:
            node[parts[-1]] = type(node[parts[-1]])(value) if node[parts[-1]] is not None else value
        except (TypeError, ValueError) as e:
            raise UserError(f"config key '{key}': cannot use value {raw!r} ({e})") from e
    if task is not None and cfg.get("task") != task:
        raise UserError(
            f"config '{spec}' is for task '{cfg.get('task')}', not '{task}': pick the matching config"
        )
    cfg.lock()
    return cfg


def config_fingerprint(cfg: ml_collections.ConfigDict) -> str:
    """A stable hash of a config, used to refuse mixing outputs of two configs."""
    import hashlib

    return hashlib.sha256(cfg.to_json(sort_keys=True).encode()).hexdigest()[:16]
