"""Horizon solver against OSQP and CVXPY; gradients against finite differences.

Compared:
* the convex version (squared objective, fixed linearised half-spaces) on
  random instances against CVXPY/Clarabel (Euclidean velocity ball, an SOCP)
  and OSQP (per-axis box, a QP): objective within 1e-3 relative, half-space
  violation <= 1e-5 m, velocity bound exact;
* the batch-minor kernel, whole and in padded sequential groups, against
  ``jax.vmap(solve_convex)`` (same iterates);
* the paper's sum-of-norms objective and its smooth variant against CVXPY;
* ``jax.grad`` of the command through ``mpc.solve`` with respect to alpha,
  goal, u_max and the weights against central finite differences (float64);
* a closed loop (``lax.scan`` over ticks, ``vmap`` over episodes): no
  recompilation, speed bound every tick, goal reached.
"""

import cvxpy as cp
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mpc
from mpc import reference as ref
from mpc.admm import admm_convex_batched

KEYS = ("x0", "x_w", "alpha", "normals", "offsets")


def _convex(norm, n, seed=0, **kw):
    cfg = mpc.MPCConfig(objective="squared", velocity_norm=norm, iterations=120,
                        relinearize=False, waypoints=False, **kw)  # fmt: skip
    prm = cfg.params()
    pr = ref.random_problems(seed, cfg, prm, n)
    f = jax.jit(jax.vmap(lambda *a: mpc.solve_convex(cfg, prm, *a)[0]))
    u = np.asarray(f(*[jnp.asarray(pr[k]) for k in KEYS]))
    return cfg, prm, pr, u


def _check(cfg, prm, pr, u, i, u_ref, tol=1e-3, vtol=1e-5):
    d = ref.qp_data(cfg, prm, *[pr[k][i] for k in KEYS])
    f, f_ref = ref.qp_objective(d, u[i]), ref.qp_objective(d, u_ref)
    assert abs(f - f_ref) <= tol * abs(f_ref) + 1e-12, (i, f, f_ref)
    viol = mpc.halfspace_violation(
        jnp.asarray(pr["x0"][i]), jnp.asarray(u[i]), cfg.dt,
        jnp.asarray(pr["normals"][i]), jnp.asarray(pr["offsets"][i]),
    )  # fmt: skip
    assert float(viol) <= vtol, i
    return d


def test_convex_l2_matches_cvxpy():
    cfg, prm, pr, u = _convex("l2", 8)
    for i in range(8):
        d = ref.qp_data(cfg, prm, *[pr[k][i] for k in KEYS])
        _check(cfg, prm, pr, u, i, ref.solve_cvxpy(d, "l2"))
        bound = pr["alpha"][i] * float(prm.u_max)
        assert np.linalg.norm(u[i][:, :3], axis=1).max() <= bound * (1 + 1e-6)


def test_convex_box_matches_osqp_and_batched_kernel():
    cfg, prm, pr, u = _convex("inf", 8, seed=3)
    datas = [ref.qp_data(cfg, prm, *[pr[k][i] for k in KEYS]) for i in range(8)]
    osqp = ref.OSQPSolver(datas[0], eps=1e-7, polish=True)
    for i in range(8):
        u_ref, status = osqp.solve(datas[i])
        assert status == "solved"
        _check(cfg, prm, pr, u, i, u_ref)
        u_cl, status = ref.solve_clarabel(datas[i])  # the bench's reference, direct
        assert status == "Solved"
        _check(cfg, prm, pr, u, i, u_cl)
        assert np.all(np.abs(u[i]) <= pr["alpha"][i] * datas[i].vmax * (1 + 1e-6))
    args = [jnp.asarray(pr[k]) for k in KEYS]
    ub = admm_convex_batched(cfg, prm, *args)
    np.testing.assert_allclose(np.asarray(ub), u, atol=2e-6 * float(prm.u_max) * 100)
    # Sequential groups of 3 (8 = 3 + 3 + 2 padded): the same iterates.
    uc = jax.jit(lambda *a: admm_convex_batched(cfg, prm, *a, chunk=3))(*args)
    np.testing.assert_allclose(np.asarray(uc), u, atol=2e-6 * float(prm.u_max) * 100)


def test_osqp_setup_leaves_the_problem_untouched():
    """OSQP scales the arrays given to its setup in place; the set-up problem is then
    solved (and used as a reference) like any other, so its data must not change."""
    cfg, prm, pr, _ = _convex("inf", 2)
    datas = [ref.qp_data(cfg, prm, *[pr[k][i] for k in KEYS]) for i in range(2)]
    before = [a.copy() for a in (datas[0].P.data, datas[0].A.data, datas[0].q, datas[0].l)]
    osqp = ref.OSQPSolver(datas[0])
    u1 = osqp.solve(datas[1])[0]
    u0 = osqp.solve(datas[0])[0]
    after = (datas[0].P.data, datas[0].A.data, datas[0].q, datas[0].l)
    assert all(np.array_equal(a, b) for a, b in zip(before, after))
    for i in range(2):  # both OSQP plans (of its set-up problem too) match Clarabel's
        _check(cfg, prm, pr, np.stack([u0, u1]), i, ref.solve_clarabel(datas[i])[0])


def test_every_float_product_asks_for_full_precision():
    """XLA:GPU lets cuBLAS run float32 dots in TF32 by default; on an H100 that left the
    batched solve 0.076 u_max away from the float32 plans (measured 2026-12-15). Compared:
    the precision of every dot in the lowered batched and single solves."""
    cfg, prm, pr, _ = _convex("inf", 2)
    args = [jnp.asarray(pr[k]) for k in KEYS]
    for fn, fn_args in (
        (lambda *a: admm_convex_batched(cfg, prm, *a), args),
        (lambda *a: mpc.solve_convex(cfg, prm, *a)[0], [x[0] for x in args]),
    ):
        text = jax.jit(fn).lower(*fn_args).as_text()
        dots = [ln for ln in text.splitlines() if "dot_general" in ln]
        assert dots and all("HIGHEST" in ln for ln in dots), dots


def test_params_known_at_trace_time_give_the_same_plans():
    # Known params: the V-system operator is formed while tracing (constants of the
    # compiled solve); traced params: formed at run time. Same plans, one solve and batched,
    # and the non-shared path (a per-problem rho, "smooth") as well.
    cfg, prm, pr, u = _convex("inf", 4, seed=5)
    args = [jnp.asarray(pr[k]) for k in KEYS]
    traced = jax.jit(jax.vmap(lambda q, *a: mpc.solve_convex(cfg, q, *a)[0], (None,) + (0,) * 5))
    scale = 1e-4 * float(prm.u_max)  # float rounding (constants folded vs run time)
    np.testing.assert_allclose(np.asarray(traced(prm, *args)), u, atol=scale)
    batched = jax.jit(lambda q, *a: admm_convex_batched(cfg, q, *a))
    np.testing.assert_allclose(np.asarray(batched(prm, *args)), u, atol=scale)
    smooth = cfg.replace(objective="smooth")
    one = lambda q, *a: mpc.solve_convex(smooth, q, *a)[0]
    u_known = jax.jit(jax.vmap(lambda *a: one(prm, *a)))(*args)
    u_traced = jax.jit(jax.vmap(one, (None,) + (0,) * 5))(prm, *args)
    np.testing.assert_allclose(np.asarray(u_known), np.asarray(u_traced), atol=scale)


def _cvxpy_norm(cfg, prm, pr, i, delta):
    p, dt = cfg.horizon, cfg.dt
    x0, xw = pr["x0"][i].astype(float), pr["x_w"][i].astype(float)
    U = cp.Variable((p, 4))
    X = x0[None] + dt * cp.cumsum(U, axis=0)
    w = np.sqrt([prm.w_pos] * 3 + [prm.w_rot]).astype(float)
    E = cp.multiply(np.tile(w, (p, 1)), np.tile(xw, (p, 1)) - X)
    if delta == 0:
        obj = cp.sum(cp.norm(E, 2, axis=1))
    else:
        obj = cp.sum(cp.norm(cp.hstack([E, np.full((p, 1), delta)]), 2, axis=1)) - p * delta
    a = float(pr["alpha"][i])
    cons = [cp.norm(U[:, :3], 2, axis=1) <= a * float(prm.u_max),
            cp.abs(U[:, 3]) <= a * float(prm.rot_max),
            cp.sum(cp.multiply(pr["normals"][i], X[:, :3]), axis=1) >= pr["offsets"][i]]  # fmt: skip
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=cp.CLARABEL)
    return prob.value


@pytest.mark.parametrize("objective,tol", [("norm", 2e-3), ("smooth", 1e-3)])
def test_nonsmooth_objectives_match_cvxpy(objective, tol):
    cfg = mpc.MPCConfig(objective=objective, iterations=200, relinearize=False, waypoints=False)
    prm = cfg.params()
    pr = ref.random_problems(5, cfg, prm, 6)
    f = jax.jit(jax.vmap(lambda *a: mpc.solve_convex(cfg, prm, *a)[0]))
    u = f(*[jnp.asarray(pr[k]) for k in KEYS])
    for i in range(6):
        val = float(
            mpc.objective(cfg, prm, jnp.asarray(pr["x0"][i]), jnp.asarray(pr["x_w"][i]), u[i])
        )
        delta = 0.0 if objective == "norm" else cfg.smooth_delta
        ref_val = _cvxpy_norm(cfg, prm, pr, i, delta)
        assert val <= ref_val * (1 + tol) + 1e-9, (i, val, ref_val)
        viol = mpc.halfspace_violation(jnp.asarray(pr["x0"][i]), u[i], cfg.dt,
                                       jnp.asarray(pr["normals"][i]), jnp.asarray(pr["offsets"][i]))  # fmt: skip
        assert float(viol) <= 1e-5


def test_fista_method_reaches_reference():
    cfg, prm, pr, u = _convex("l2", 3, seed=7, method="fista", rho=30.0)
    # FISTA needs many more iterations (why ADMM is the default): with 600 it
    # gets within 1e-2 (measured up to 4e-3), short of ADMM's 1e-3 at 120.
    cfg = cfg.replace(iterations=600)
    f = jax.jit(jax.vmap(lambda *a: mpc.solve_convex(cfg, prm, *a)[0]))
    u = np.asarray(f(*[jnp.asarray(pr[k]) for k in KEYS]))
    for i in range(3):
        d = ref.qp_data(cfg, prm, *[pr[k][i] for k in KEYS])
        _check(cfg, prm, pr, u, i, ref.solve_cvxpy(d, "l2"), tol=1e-2, vtol=1e-4)


OBST = np.array([[0.02, 0.06, 0.1], [0.004, 0.0, -0.01]])
TROCAR = np.array([-0.05, 0.0, 0.1])


def _loss(alpha, goal, u_max, w_pos, w_eff, x, obst):
    cfg = mpc.MPCConfig(horizon=6, iterations=40)
    r = jnp.array([1.0, -2.0, 0.5, 0.3])
    prm = cfg.params(jnp.float64).replace(u_max=u_max, w_pos=w_pos, w_effort=w_eff)
    _, u, _ = mpc.solve(cfg, mpc.init(cfg, x), x, goal, alpha, obst, jnp.asarray(TROCAR), prm)
    return jnp.dot(u, r) / 0.03


def test_gradients_match_finite_differences():
    """Saturated speed, unsaturated (effort-weighted) and an active capsule constraint."""
    with jax.enable_x64(True):
        loss = jax.jit(_loss)
        grad = jax.jit(jax.grad(_loss, argnums=tuple(range(5))))
        x = jnp.array([-0.01, 0.0, 0.0, 0.1])
        for goal_off, far in [(0.02, True), (0.0006, True), (0.02, False)]:
            goal = jnp.array([-0.01 + goal_off, 0.3 * goal_off, 0.0, 0.3])
            obst = jnp.asarray(OBST + (0.5 if far else 0.0))
            args = (jnp.float64(0.6), goal, jnp.float64(0.03), jnp.float64(1.0), jnp.float64(50.0))
            grads = grad(*args, x, obst)
            for k, (a, g) in enumerate(zip(args, grads)):
                a = np.asarray(a)
                h = 1e-7 * max(1.0, float(np.abs(a).max()))
                flat = a.reshape(-1)
                for j in range(flat.size):
                    e = np.zeros_like(flat)
                    e[j] = h
                    up, dn = list(args), list(args)
                    up[k] = jnp.asarray((flat + e).reshape(a.shape))
                    dn[k] = jnp.asarray((flat - e).reshape(a.shape))
                    fd = (float(loss(*up, x, obst)) - float(loss(*dn, x, obst))) / (2 * h)
                    gj = float(np.asarray(g).reshape(-1)[j])
                    assert np.isfinite(gj)
                    assert abs(gj - fd) <= 1e-4 * max(1.0, abs(fd)), (goal_off, far, k, j, gj, fd)
            assert any(float(np.abs(np.asarray(g)).max()) > 1e-3 for g in grads)


def test_closed_loop_scan_vmap():
    cfg = mpc.MPCConfig(iterations=40)
    ticks = 60
    x0 = jnp.array([[-0.02, 0.0, 0.0, 0.0], [0.0, 0.02, 0.01, 0.5], [0.01, -0.01, 0.0, -0.2]])
    goal = x0 + jnp.array([0.015, -0.005, 0.005, 0.2])
    alpha = jnp.array([1.0, 0.5, 0.2])
    obst = jnp.asarray(OBST + 1.0)
    trocar = jnp.asarray(TROCAR)
    traces = []

    def rollout(x0, goal, alpha):
        traces.append(1)

        def tick(carry, _):
            st, x = carry
            st, u, info = mpc.solve(cfg, st, x, goal, alpha, obst, trocar)
            return (st, x + cfg.dt * u), (u, info.flag)

        (_, xf), (us, flags) = jax.lax.scan(tick, (mpc.init(cfg, x0), x0), None, length=ticks)
        return xf, us, flags

    f = jax.jit(jax.vmap(rollout))
    xf, us, flags = f(x0, goal, alpha)
    f(x0 + 1e-3, goal, alpha)  # same shapes: no second trace
    assert len(traces) == 1
    speed = np.linalg.norm(np.asarray(us)[..., :3], axis=-1)
    assert np.all(speed <= np.asarray(alpha)[:, None] * cfg.u_max * (1 + 1e-6))
    assert np.all(np.asarray(flags) & mpc.FLAG_INVALID_INPUT == 0)
    # alpha = 1 and 0.5 reach the goal (1.7 cm at <= 1.5 cm/s over 3 s); 0.2 moves 1.8 cm max
    err = np.linalg.norm(np.asarray(xf - goal)[:, :3], axis=-1)
    assert err[0] < 5e-4 and err[1] < 5e-4
    assert err[2] < np.linalg.norm(np.asarray(goal - x0)[2, :3])


def test_bench_quick_smoke(capsys):
    import argparse
    import json

    from jspartan.bench import mpc as bench

    p = argparse.ArgumentParser()
    bench.add_arguments(p)
    args = p.parse_args(["--json", "--quick", "--batch", "16", "--osqp-problems", "8",
                         "--repeats", "1", "--horizon", "5", "--iterations", "20"])  # fmt: skip
    assert bench.run(args) == 0
    out = json.loads(capsys.readouterr().out)
    for k in ("speedup_vs_osqp", "objective_gap", "max_constraint_violation", "cpu_solve_us"):
        assert np.isfinite(out[k])
