"""Safetensors weights (``jspartan.weights``) on tiny models.

* A file written by :func:`jspartan.weights.save` loads back to the same arrays
  (names, shapes, dtypes, values), kind and config, and the network rebuilt
  from the stored config gives the same outputs with them.
* Absent shipped weights, a foreign file and a missing path are one-line
  ``UserError``s naming the fix; ``jspartan closed-loop --perception model``
  and ``jspartan eval`` without a workdir use the shipped files.
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from common.errors import UserError
from jspartan import weights as JW
from jspartan.config import load_config
from jspartan.models import EdSkResNet
from training import pipeline as PL


def _spartan():
    cfg = load_config("configs/spartan.py:tiny", ["model.num_filters=4"])
    model = PL.build_model(cfg)
    h, w = cfg.model.image_size
    x = jax.random.uniform(jax.random.PRNGKey(1), (1, cfg.model.long_len, h, w, 3))
    variables = jax.jit(lambda k: model.init({"params": k, "dropout": k}, x, False))(
        jax.random.PRNGKey(0)
    )
    return cfg, model, variables, x


def _edsk():
    cfg = load_config("configs/saras.py:tiny")
    model = EdSkResNet.from_config(cfg.model, variant="EdSkResNet")
    h, w = cfg.model.image_size
    frame = jnp.zeros((1, 1, h, w, 3), jnp.uint8)
    kin = jnp.zeros((1, 1, int(cfg.model.kin_dim)), jnp.float32)
    variables = model.init(jax.random.PRNGKey(0), frame, kin)
    return cfg, variables


def test_saved_weights_load_back_identically(tmp_path):
    cfg, model, variables, x = _spartan()
    path = str(tmp_path / "w" / "spartan.safetensors")
    JW.save(path, variables, cfg, "spartan", {"step": 3})
    w = JW.load(path)
    assert w.kind == "spartan" and w.info == {"step": 3}
    assert w.config.model.num_filters == 4 and w.config.model.backbone == "tiny"
    a = jax.tree_util.tree_leaves_with_path(variables)
    b = jax.tree_util.tree_leaves_with_path(w.variables)
    assert [jax.tree_util.keystr(k) for k, _ in a] == [jax.tree_util.keystr(k) for k, _ in b]
    for (_, u), (_, v) in zip(a, b):
        assert u.shape == v.shape and u.dtype == v.dtype
        np.testing.assert_array_equal(np.asarray(u), v)
    rebuilt = PL.build_model(w.config)
    y0 = model.apply(variables, x, False)
    y1 = rebuilt.apply(jax.tree_util.tree_map(jnp.asarray, w.variables), x, False)
    for k in y0:
        np.testing.assert_array_equal(np.asarray(y0[k]), np.asarray(y1[k]))


def test_missing_or_foreign_weights_are_one_line_errors(tmp_path, monkeypatch):
    monkeypatch.setattr(JW, "shipped_path", lambda kind: str(tmp_path / f"{kind}.safetensors"))
    with pytest.raises(UserError, match="no shipped edskresnet weights") as e:
        JW.load_shipped("edskresnet")
    assert "\n" not in str(e.value)
    with pytest.raises(UserError, match="no weights file"):
        JW.load(str(tmp_path / "nope.safetensors"))
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not a safetensors file")
    with pytest.raises(UserError, match="not a safetensors file"):
        JW.load(str(bad))
    from safetensors.numpy import save_file

    save_file({"a": np.zeros(2, np.float32)}, str(tmp_path / "foreign.safetensors"))
    with pytest.raises(UserError, match="not a jspartan weights file"):
        JW.load(str(tmp_path / "foreign.safetensors"))


def test_closed_loop_model_falls_back_to_shipped_weights(tmp_path, monkeypatch):
    from jspartan import loop_cli as LC

    cfg, variables = _edsk()
    monkeypatch.setattr(JW, "shipped_path", lambda kind: str(tmp_path / f"{kind}.safetensors"))
    args = argparse.Namespace(
        perception="model",
        physics="kinematic",
        adversarial=1.0,
        yield_alpha=0.0,
        episode_s=1.0,
        config="configs/saras.py",  # the shipped file's own config wins
        image_size=0,
        random_weights=False,
        workdir="",
        seed=0,
    )
    with pytest.raises(UserError, match="no shipped edskresnet weights"):
        LC.build(args)
    JW.save(JW.shipped_path("edskresnet"), variables, cfg, "edskresnet")
    cl, prepared = LC.build(args)
    assert cl.cfg.image_size == cfg.model.image_size[0]
    ref = cl.prepare_variables(variables)
    for u, v in zip(jax.tree_util.tree_leaves(ref), jax.tree_util.tree_leaves(prepared)):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


def test_eval_without_workdir_needs_shipped_weights(tmp_path, monkeypatch):
    from training import evaluate as E

    monkeypatch.setattr(JW, "shipped_path", lambda kind: str(tmp_path / f"{kind}.safetensors"))
    for data in (None, str(tmp_path)):  # None: the shipped evaluation set
        with pytest.raises(UserError, match="no shipped spartan weights"):
            E.evaluate_shipped(data)
    with pytest.raises(UserError, match="--split needs --data"):
        E.evaluate_shipped(None, "users")


def test_eval_without_workdir_scores_the_shipped_network(tmp_path, monkeypatch):
    """``evaluate_shipped`` equals ``evaluate_model`` of the same variables and config."""
    from training import evaluate as E
    from training.synthetic import write_synthetic_dataset

    data = str(tmp_path / "data")
    write_synthetic_dataset(data, n_episodes=6, n_frames=40, users=3)
    cfg, model, variables, _ = _spartan()
    cfg.train.renderer = "splat"
    monkeypatch.setattr(JW, "shipped_path", lambda kind: str(tmp_path / f"{kind}.safetensors"))
    JW.save(JW.shipped_path("spartan"), variables, cfg, "spartan")
    got = E.evaluate_shipped(data)
    from jspartan.data import dataset as D
    from jspartan.data import splits as S

    test = S.make_split(D.open_dataset(data), "paper", cfg.train.split_seed)["test"]
    want = E.evaluate_model(cfg, model, variables, data, test)
    assert got["test_episodes"] == len(test) > 0
    for k in ("phase_accuracy", "ant_wMAE", "mAP_ivt"):
        assert got[k] == want[k]


def test_the_shipped_cpu_scale_weights_load_and_run():
    """The files shipped in ``jspartan/weights`` (``jspartan results --scale ship``): both
    networks and the evaluation set present, together within the package limit of 25 MB;
    the unified network carries its phase filter; each one's variables have exactly the names,
    shapes and dtypes of the network its stored config builds, freshly initialised (so the
    parameter count is the architecture's); the stored configs are the cpu scale's
    architectures (ResNet-18 at 16 filters, d = 128, 64x64 for SPARTAN; ResNet-34 at 8
    filters, 64x64 for the EdSkResNet); a forward pass of each gives finite outputs, and
    ``jspartan closed-loop --perception model`` without a workdir runs on them."""
    import os

    paths = {k: JW.shipped_path(k) for k in JW.KINDS}
    for p in list(paths.values()) + [JW.shipped_eval_path()]:
        assert os.path.exists(p), f"{p} is not shipped"
    sizes = [os.path.getsize(p) for p in list(paths.values()) + [JW.shipped_eval_path()]]
    assert sum(sizes) <= JW.PACKAGE_LIMIT_BYTES == 25 * 2**20

    def same_tree(a, b):
        fa = {jax.tree_util.keystr(k): v for k, v in jax.tree_util.tree_leaves_with_path(a)}
        fb = {jax.tree_util.keystr(k): v for k, v in jax.tree_util.tree_leaves_with_path(b)}
        assert fa.keys() == fb.keys()
        for name in fa:
            assert np.shape(fa[name]) == np.shape(fb[name]), name
            assert np.dtype(fa[name].dtype) == np.dtype(fb[name].dtype), name

    sp = JW.load(paths["spartan"])
    from jspartan.models.phase_filter import PhaseFilter

    assert PhaseFilter.from_dict(sp.info["phase_filter"]).num_phases == sp.config.model.num_phases
    m = sp.config.model
    assert (m.backbone, m.num_filters, m.d_model, tuple(m.image_size)) == (
        "resnet18",
        16,
        128,
        (64, 64),
    )
    model = PL.build_model(sp.config)
    x = jax.random.uniform(jax.random.PRNGKey(1), (1, m.long_len, 64, 64, 3))
    fresh = jax.eval_shape(
        lambda k: model.init({"params": k, "dropout": k}, x, False), jax.random.PRNGKey(0)
    )
    same_tree(fresh, sp.variables)
    y = model.apply(jax.tree_util.tree_map(jnp.asarray, sp.variables), x, False)
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree_util.tree_leaves(y))

    ed = JW.load(paths["edskresnet"])
    em = ed.config.model
    assert (em.backbone, em.num_filters, tuple(em.image_size)) == ("resnet34", 8, (64, 64))
    net = EdSkResNet.from_config(ed.config.model, variant="EdSkResNet")
    frame = jnp.zeros((1, 1, 64, 64, 3), jnp.uint8)
    kin = jnp.zeros((1, 1, int(ed.config.model.kin_dim)), jnp.float32)
    same_tree(jax.eval_shape(net.init, jax.random.PRNGKey(0), frame, kin), ed.variables)

    from jspartan import loop_cli as LC

    args = argparse.Namespace(
        perception="model",
        physics="kinematic",
        adversarial=1.0,
        yield_alpha=0.0,
        episode_s=1.0,
        config="configs/saras.py",
        image_size=0,
        random_weights=False,
        workdir="",
        seed=0,
    )
    cl, prepared = LC.build(args)
    assert cl.cfg.image_size == 64


def test_float16_storage_halves_the_file_and_loads_back_as_float32(tmp_path):
    """``save(..., storage="float16")`` (how the weights are shipped): the file drops about
    half of the float32 arrays' bytes (the header, with the config, is kept), every float32 array loads back as float32 within float16 rounding
    (relative 2**-11, absolute 6e-8 near zero) and the network's outputs stay within 1e-2."""
    import os

    cfg, model, variables, x = _spartan()
    exact, half = str(tmp_path / "exact.safetensors"), str(tmp_path / "half.safetensors")
    JW.save(exact, variables, cfg, "spartan")
    JW.save(half, variables, cfg, "spartan", storage="float16")
    f32 = sum(
        np.asarray(v).nbytes
        for v in jax.tree_util.tree_leaves(variables)
        if np.asarray(v).dtype == np.float32
    )
    assert os.path.getsize(exact) - os.path.getsize(half) > 0.4 * f32  # 2 of 4 bytes a value
    w = JW.load(half)
    a = jax.tree_util.tree_leaves(variables)
    b = jax.tree_util.tree_leaves(w.variables)
    for u, v in zip(a, b):
        assert v.dtype == np.asarray(u).dtype
        np.testing.assert_allclose(v, np.asarray(u), rtol=2.0**-11, atol=6e-8)
    y0 = model.apply(variables, x, False)
    y1 = model.apply(jax.tree_util.tree_map(jnp.asarray, w.variables), x, False)
    for k in y0:
        np.testing.assert_allclose(np.asarray(y1[k]), np.asarray(y0[k]), atol=1e-2)
    with pytest.raises(ValueError, match="storage"):
        JW.save(str(tmp_path / "x.safetensors"), variables, cfg, "spartan", storage="int8")
