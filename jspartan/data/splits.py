"""Train/test splits of a dataset: by episode (the paper's 41/5) and leave-users-out.

Splits are pure functions of the manifest and a seed, so training and
evaluation (``jspartan eval``) recompute the same split from the workdir's
config without storing episode lists. The SPARTAN paper tests on 5 of its 46
recordings; :func:`episode_split` keeps that ratio for other dataset sizes
(``round(5 / 46 * n)``, at least 1). :func:`users_split` holds out whole
simulated users, the harder generalisation test: no test episode comes from a
user seen in training.
"""

from __future__ import annotations

import numpy as np

from common.errors import UserError

KINDS = ("paper", "users")
PAPER_TEST_FRACTION = 5 / 46


def _check(n: int) -> None:
    if n < 2:
        raise UserError(f"a split needs at least 2 episodes, the dataset has {n}: generate more")


def episode_split(n_episodes: int, n_test: int | None = None, seed: int = 0) -> dict:
    """Random episode split; 46 episodes give 41 train / 5 test as in the paper.

    Args:
      n_episodes: number of episodes in the dataset.
      n_test: test episodes (default ``round(5/46 * n)``, at least 1).
      seed: permutation seed.

    Returns:
      dict ``train``, ``test``: sorted lists of episode indices (disjoint, covering all).
    """
    _check(n_episodes)
    if n_test is None:
        n_test = max(1, int(round(PAPER_TEST_FRACTION * n_episodes)))
    if not 1 <= n_test < n_episodes:
        raise UserError(f"n_test must be in [1, {n_episodes - 1}], got {n_test}")
    perm = np.random.default_rng(seed).permutation(n_episodes)
    return {"train": sorted(map(int, perm[n_test:])), "test": sorted(map(int, perm[:n_test]))}


def users_split(users: list[int], n_users_out: int = 1, seed: int = 0) -> dict:
    """Leave-users-out split: every episode of ``n_users_out`` held-out users is a test episode.

    Args:
      users: user id of each episode (``manifest["episodes"][i]["user"]``).
      n_users_out: how many distinct users to hold out.
      seed: which users (a permutation of the distinct ids).

    Returns:
      dict ``train``, ``test`` (sorted episode indices) and ``test_users``.
    """
    users = [int(u) for u in users]
    _check(len(users))
    distinct = sorted(set(users))
    if not 1 <= n_users_out < len(distinct):
        raise UserError(
            f"n_users_out must be in [1, {len(distinct) - 1}] for {len(distinct)} users, "
            f"got {n_users_out}"
        )
    out = sorted(int(u) for u in np.random.default_rng(seed).permutation(distinct)[:n_users_out])
    test = [i for i, u in enumerate(users) if u in out]
    train = [i for i, u in enumerate(users) if u not in out]
    return {"train": train, "test": test, "test_users": out}


def make_split(
    manifest: dict,
    kind: str = "paper",
    seed: int = 0,
    n_test: int | None = None,
    n_users_out: int = 1,
) -> dict:
    """The split ``kind`` ("paper" or "users") of a dataset manifest."""
    eps = sorted(manifest["episodes"], key=lambda e: e["index"])
    if [e["index"] for e in eps] != list(range(len(eps))):
        raise UserError("dataset episodes are not numbered 0..n-1: re-run `jspartan generate`")
    if kind == "paper":
        return episode_split(len(eps), n_test, seed)
    if kind == "users":
        return users_split([e["user"] for e in eps], n_users_out, seed)
    raise UserError(f"unknown split '{kind}': use one of {', '.join(KINDS)}")
