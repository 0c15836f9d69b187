"""The one-kernel Pallas solve against the XLA batched solve and against OSQP.

Compared: ``mpc.pallas_admm.admm_convex_batched_pallas`` (run in the Pallas
interpreter here; the same kernel is compiled by Triton on a GPU) against
``mpc.admm.admm_convex_batched`` (same iteration, dense T^-1 instead of the
Thomas sweep: equal to float rounding) and against polished OSQP (objective
and constraint violation, as tests/test_mpc_solver.py); the loop ``unroll``
gives the same plans (to float rounding).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mpc
from mpc import reference as ref
from mpc.admm import admm_convex_batched
from mpc.pallas_admm import admm_convex_batched_pallas

KEYS = ("x0", "x_w", "alpha", "normals", "offsets")


def _problems(norm, n, seed, iterations=60):
    cfg = mpc.MPCConfig(objective="squared", velocity_norm=norm, iterations=iterations,
                        relinearize=False, waypoints=False)  # fmt: skip
    prm = cfg.params()
    pr = ref.random_problems(seed, cfg, prm, n)
    return cfg, prm, pr, [jnp.asarray(pr[k]) for k in KEYS]


@pytest.mark.parametrize("norm", ["l2", "inf"])
def test_pallas_matches_xla_batched(norm):
    cfg, prm, _, args = _problems(norm, 5, seed=1)
    u_xla = np.asarray(admm_convex_batched(cfg, prm, *args))
    # Concrete params: the factors are baked into the kernel; block 4 pads 5 -> 8.
    u_pl = np.asarray(admm_convex_batched_pallas(cfg, prm, *args, block=4, interpret=True))
    scale = np.array([float(prm.u_max)] * 3 + [float(prm.rot_max)])  # per column, as vmax
    np.testing.assert_allclose(u_pl / scale, u_xla / scale, atol=1e-5)
    # Traced params (under jit): the factors travel as input rows; same plans.
    f = jax.jit(lambda q, *a: admm_convex_batched_pallas(cfg, q, *a, block=8, interpret=True))
    np.testing.assert_allclose(np.asarray(f(prm, *args)) / scale, u_pl / scale, atol=1e-5)
    assert np.abs(u_pl[..., :3]).max() > 0.1 * scale[0]  # not a trivial zero plan


def test_pallas_matches_osqp_and_bounds():
    cfg, prm, pr, args = _problems("inf", 4, seed=3, iterations=200)
    u = np.asarray(admm_convex_batched_pallas(cfg, prm, *args, block=4, interpret=True))
    datas = [ref.qp_data(cfg, prm, *[pr[k][i] for k in KEYS]) for i in range(4)]
    osqp = ref.OSQPSolver(datas[0], eps=1e-7, polish=True)
    for i, d in enumerate(datas):
        u_ref, status = osqp.solve(d)
        assert status == "solved"
        f, f_ref = ref.qp_objective(d, u[i]), ref.qp_objective(d, u_ref)
        assert abs(f - f_ref) <= 1e-3 * abs(f_ref) + 1e-12, (i, f, f_ref)
        viol = mpc.halfspace_violation(
            args[0][i], jnp.asarray(u[i]), cfg.dt, args[3][i], args[4][i]
        )
        assert float(viol) <= 1e-5, i
        assert np.all(np.abs(u[i]) <= pr["alpha"][i] * d.vmax * (1 + 1e-6))


def test_unroll_gives_same_plans():
    cfg, prm, _, args = _problems("l2", 3, seed=2, iterations=20)
    u1 = np.asarray(admm_convex_batched(cfg, prm, *args))
    u5 = np.asarray(jax.jit(lambda *a: admm_convex_batched(cfg.replace(unroll=5), prm, *a))(*args))
    scale = np.array([float(prm.u_max)] * 3 + [float(prm.rot_max)])
    # The same iteration; XLA fuses the unrolled steps differently (float rounding only).
    np.testing.assert_allclose(u5 / scale, u1 / scale, atol=1e-5)
    with pytest.raises(ValueError, match="unroll"):
        mpc.MPCConfig(unroll=0)
    with pytest.raises(ValueError, match="squared"):
        admm_convex_batched_pallas(cfg.replace(objective="smooth"), prm, *args, interpret=True)


@pytest.mark.parametrize("traced", [False, True])
def test_kernel_lowers_to_triton_for_cuda(traced):
    """Pallas' Triton lowering of the kernel runs here too (cross-platform export for CUDA):
    every op and ref access has a Triton rule; both factor modes (baked, input rows)."""
    from jax import export

    cfg, prm, _, args = _problems("l2", 64, seed=0, iterations=8)
    kw = dict(block=32, num_warps=1, interpret=False)
    if traced:
        f, args = jax.jit(lambda q, *a: admm_convex_batched_pallas(cfg, q, *a, **kw)), [prm, *args]
    else:
        f = jax.jit(lambda *a: admm_convex_batched_pallas(cfg, prm, *a, **kw))
    triton = "__gpu$xla.gpu.triton"
    checks = [export.DisabledSafetyCheck.custom_call(triton)]
    exp = export.export(f, platforms=["cuda"], disabled_checks=checks)(*args)
    assert triton in exp.mlir_module()


def test_batched_scaling_has_finite_gradients_at_unused_half_spaces():
    """``mpc.admm.batched_scaled`` with one problem's half-space normals all zero (unused
    slots): the gradient of the scaled offsets with respect to the normals and offsets is
    finite everywhere (a plain norm's gradient is NaN at zero) and zero at the unused rows."""
    from mpc.admm import batched_scaled

    cfg, prm, _, args = _problems("l2", 3, 0)
    a = dict(zip(KEYS, args))
    normals = a["normals"].at[0].set(0.0)

    def f(n, off):
        _, _, n_hat, c = batched_scaled(cfg, prm, a["x0"], a["x_w"], n, off)
        return jnp.sum(c) + jnp.sum(n_hat)

    gn, go = jax.grad(f, argnums=(0, 1))(normals, a["offsets"])
    assert np.isfinite(np.asarray(gn)).all() and np.isfinite(np.asarray(go)).all()
    assert not np.asarray(gn[0]).any() and not np.asarray(go[0]).any()
