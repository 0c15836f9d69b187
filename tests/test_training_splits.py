"""Splits: the paper's 41/5 on 46 episodes, leave-users-out disjointness, and user errors."""

import pytest

from common.errors import UserError
from jspartan.data import splits as S


def test_paper_split_is_41_5_and_partitions():
    sp = S.episode_split(46, seed=0)
    assert (len(sp["train"]), len(sp["test"])) == (41, 5)
    assert sorted(sp["train"] + sp["test"]) == list(range(46))
    assert S.episode_split(46, seed=0) == sp and S.episode_split(46, seed=1) != sp


def test_users_split_holds_out_whole_users():
    users = [i % 15 for i in range(46)]
    sp = S.users_split(users, n_users_out=2, seed=0)
    assert len(sp["test_users"]) == 2
    assert {users[i] for i in sp["test"]} == set(sp["test_users"])
    assert not {users[i] for i in sp["train"]} & set(sp["test_users"])
    assert sorted(sp["train"] + sp["test"]) == list(range(46))


def test_make_split_and_errors():
    manifest = {"episodes": [{"index": i, "user": i % 3} for i in range(6)]}
    assert len(S.make_split(manifest, "paper")["test"]) == 1
    assert S.make_split(manifest, "users", n_users_out=1)["test_users"]
    with pytest.raises(UserError, match="unknown split"):
        S.make_split(manifest, "random")
    with pytest.raises(UserError, match="n_users_out"):
        S.users_split([0, 0, 1], n_users_out=2)
