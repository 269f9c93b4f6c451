"""The fast path's optional tricks (stjax.engines.cpu_fast): the polynomial sincos against jnp.sin / jnp.cos, and the fast
path with and without each trick (they must agree to rounding)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
from stjax.engines import poly_sincos


def _ulp_err(approx, exact, dtype):
    approx = np.asarray(approx, np.float64)
    return np.max(np.abs(approx - exact) / np.spacing(np.abs(exact).astype(dtype)).astype(np.float64))


@pytest.mark.parametrize("dtype,ranges,tol", [("float64", (1.0, 10.0, 1e3, 1.6e6), 3.0),
                                              ("float32", (1.0, 10.0, 1e3, 1.28e4), 3.0)])
def test_poly_sincos_ulp(dtype, ranges, tol):
    if dtype == "float64" and not jax.config.jax_enable_x64:
        pytest.skip("needs x64")
    rng = np.random.default_rng(0)
    for r in ranges:
        x = rng.uniform(-r, r, 100_000).astype(dtype)
        # near multiples of pi/2, where the reduction cancels
        k = rng.integers(-int(r / 1.6), int(r / 1.6) + 1, 2000)
        x = np.concatenate([x, (k * (np.pi / 2)).astype(dtype)])
        s, c = jax.jit(poly_sincos)(jnp.asarray(x))
        assert s.dtype == c.dtype == jnp.dtype(dtype)
        xl = np.asarray(x, np.longdouble)  # x86 extended precision: exact to well below float64's ulp
        sr, cr = np.sin(xl), np.cos(xl)
        sj, cj = np.asarray(jnp.sin(x)), np.asarray(jnp.cos(x))
        es, ec = _ulp_err(s, sr, dtype), _ulp_err(c, cr, dtype)
        ejs, ejc = _ulp_err(sj, sr, dtype), _ulp_err(cj, cr, dtype)
        assert es <= tol and ec <= tol, (r, es, ec, ejs, ejc)
        # and within a few ulp of the library's sin / cos
        assert _ulp_err(s, np.asarray(sj, np.longdouble), dtype) <= tol + 1
        assert _ulp_err(c, np.asarray(cj, np.longdouble), dtype) <= tol + 1


def test_poly_sincos_grad():
    x = jnp.linspace(-20.0, 20.0, 101)
    ds = jax.vmap(jax.grad(lambda t: poly_sincos(t)[0]))(x)
    dc = jax.vmap(jax.grad(lambda t: poly_sincos(t)[1]))(x)
    np.testing.assert_allclose(ds, jnp.cos(x), atol=1e-6 if x.dtype == jnp.float32 else 1e-14)
    np.testing.assert_allclose(dc, -jnp.sin(x), atol=1e-6 if x.dtype == jnp.float32 else 1e-14)


def _setup(B=32):
    arm = stjax.anthropomorphic_arm()
    plant = stjax.ManipulatorPlant(arm)
    ctrl = stjax.arm_super_twisting(arm)
    task = stjax.arm_paper_task(arm)
    dist = jax.vmap(lambda k: stjax.random_cosine_disturbance(k, 4))(jax.random.split(jax.random.PRNGKey(3), B))
    x0 = stjax.montecarlo.default_initial_state(plant, task)
    # start off the reference so that the loop does something in 20 steps
    x0 = jnp.asarray(x0).at[:4].add(0.05)
    return plant, ctrl, task, dist, x0


def _run(plant, ctrl, task, dist, x0, **opts):
    # Euler keeps compiles short (the tricks do not depend on the integrator; RK4 is covered by
    # tests/test_montecarlo.py with the default tricks on).
    opts.setdefault("integrator", "euler")
    return stjax.simulate_batch(plant, ctrl, task, dist, x0=x0, in_axes=(None, None, 0, None), backend="fast",
                                horizon=0.02, dt=1e-3, **opts)


PLAIN = dict(sincos="lib", special_disturbance=False, runtime_classic=False, fold=False)
_CACHE = {}


def _case():
    if "case" not in _CACHE:
        _CACHE["case"] = _setup()
    return _CACHE["case"]


def _plain():
    if "plain" not in _CACHE:
        _CACHE["plain"] = _run(*_case(), **PLAIN)
    return _CACHE["plain"]


def _default():
    if "default" not in _CACHE:
        _CACHE["default"] = _run(*_case())  # the tricks on (the defaults)
    return _CACHE["default"]


def _check_agree(ref, out, tol):
    x_ref, x = np.asarray(ref.final_state, np.float64), np.asarray(out.final_state, np.float64)
    assert np.all(np.asarray(out.status) == np.asarray(ref.status))
    rel = np.max(np.abs(x - x_ref)) / np.max(np.abs(x_ref))
    assert rel < tol, rel
    for name in ref.metrics:
        a, b = np.asarray(out.metrics[name], np.float64), np.asarray(ref.metrics[name], np.float64)
        np.testing.assert_allclose(a, b, rtol=100 * tol, atol=100 * tol * np.max(np.abs(b)), err_msg=name)


def test_fast_path_tricks_agree():
    """Poly sincos + the cosine disturbance by formula + the run-time classic test + the folded arm constants vs the
    plain path."""
    _check_agree(_plain(), _default(), 1e-12)


def test_fast_path_tricks_agree_float32():
    plant, ctrl, task, dist, x0 = _case()
    out = _run(plant, ctrl, task, dist, jnp.asarray(x0, jnp.float32))
    assert out.final_state.dtype == jnp.float32
    _check_agree(_plain(), out, 2e-5)


def test_runtime_classic_matches_static_classic():
    """With a traced exponent (as in the Monte Carlo chunk function) the run-time test picks the sqrt/sign branch:
    the result is that of the static classic path."""
    plant, ctrl, task, dist, x0 = _case()

    def run_traced(lam):
        c = stjax.SlidingModeController(ctrl.surface, stjax.SuperTwisting(
            k1=ctrl.reaching_law.k1, k2=ctrl.reaching_law.k2, lam=lam, smooth_width=ctrl.reaching_law.smooth_width))
        return _run(plant, c, task, dist, x0).final_state

    x = jax.jit(run_traced)(jnp.asarray(-0.5))
    np.testing.assert_allclose(np.asarray(x), np.asarray(_default().final_state), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("lam,width", [(-0.5, None), (-0.3, None), (-0.5, 0.01)])
def test_runtime_classic_powers_and_derivatives(lam, width):
    """The run-time classic powers: values of the static choice, derivatives (w.r.t. s and lam) of the pow form."""
    from stjax.engines import Exponent
    from stjax.engines.cpu_fast import _powers, st_powers_joints

    rng = np.random.default_rng(1)
    sl = [jnp.asarray(rng.normal(size=8)) for _ in range(4)]
    lam = jnp.asarray(lam)
    lams = [lam] * 4
    w = None if width is None else [jnp.asarray(width)] * 4
    got = st_powers_joints(sl, lams, w, Exponent.RUNTIME)
    want = _powers(sl, lams, w, bool(lam == -0.5))
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-15, atol=0)
    ts = [jnp.asarray(rng.normal(size=8)) for _ in range(4)]
    _, d_got = jax.jvp(lambda s, l: st_powers_joints(s, [l] * 4, w, Exponent.RUNTIME), (sl, lam),
                       (ts, jnp.ones(())))
    _, d_want = jax.jvp(lambda s, l: _powers(s, [l] * 4, w, False), (sl, lam), (ts, jnp.ones(())))
    np.testing.assert_allclose(np.asarray(d_got), np.asarray(d_want), rtol=1e-14)
    assert np.all(np.isfinite(np.asarray(d_got)))


# ---- folding the arms' exact zeros and ones (stjax.engines.fold_spec)


def test_fold_spec_finds_the_exact_constants(arm):
    """Every folded entry is exactly 0 or 1 in the arm, every exact 0/1 is folded; twists of 0 and pi/2 get exact
    (cos, sin); a traced arm folds nothing."""
    from stjax.engines._fold import _FOLD_FIELDS, fold_spec

    plant, ctrl = stjax.ManipulatorPlant(arm), stjax.arm_super_twisting(arm)
    p, c = fold_spec(plant, ctrl)
    assert p == c
    spec = dict(p)
    for k in _FOLD_FIELDS:
        flat = np.asarray(getattr(arm, k)).reshape(-1)
        want = {j: float(v) for j, v in enumerate(flat) if v == 0.0 or v == 1.0}
        assert dict(spec[k]) == want, k
    assert len(spec["com"]) == 8 and len(spec["inertia"]) == 24  # the paper's arm: in-plane c.o.m., diagonal I
    assert spec["alpha_cs"] == ((0, 0.0, 1.0), (1, 1.0, 0.0), (2, 1.0, 0.0), (3, 1.0, 0.0))
    seen = []
    jax.jit(lambda a: seen.append(fold_spec(stjax.ManipulatorPlant(a), ctrl)) or jnp.zeros(()))(arm)
    assert seen[0][0] is None and seen[0][1] == c  # traced plant: nothing; the closed-over controller: concrete


def test_fold_batched_plant_keeps_entries_that_differ(arm):
    """A batched plant whose realisations differ in one entry that is zero in the others: that entry is not folded,
    and the fast path still agrees with vmap(simulate) per realisation."""
    from stjax.engines import fold_spec

    com = jnp.stack([jnp.asarray(arm.com), jnp.asarray(arm.com).at[1, 1].set(0.004)])
    plant1 = stjax.ManipulatorPlant(arm)
    plants = jax.tree_util.tree_map(lambda a: jnp.stack([jnp.asarray(a)] * 2), plant1)
    plants = eqx.tree_at(lambda p: p.arm.com, plants, com)
    ctrl = stjax.arm_super_twisting(arm)
    p, _ = fold_spec(plants, ctrl, (0, None, 0, None))
    folded_com = {j for j, _ in dict(p)["com"]}
    assert 4 not in folded_com and {0, 2, 5} <= folded_com  # com[1, 1] is flat index 4
    task = stjax.arm_paper_task(arm)
    x0 = jnp.asarray(stjax.montecarlo.default_initial_state(stjax.ManipulatorPlant(arm), task)).at[:4].add(0.05)
    kw = dict(x0=x0, in_axes=(0, None, None, None), horizon=0.01, dt=1e-3, integrator="euler")
    fast = stjax.simulate_batch(plants, ctrl, task, None, backend="fast", **kw)
    ref = stjax.simulate_batch(plants, ctrl, task, None, backend="generic", **kw)
    np.testing.assert_allclose(fast.final_state, ref.final_state, rtol=1e-12, atol=1e-13)
    assert float(jnp.max(jnp.abs(fast.final_state[0] - fast.final_state[1]))) > 1e-9  # the entry matters


def test_fold_removes_work(arm):
    """The folded forward dynamics is a much shorter program (the point of folding): fewer than 75 % of the
    unfolded one's equations for the paper's arm."""
    from stjax.engines import _fold, _rigid_body

    plant, ctrl = stjax.ManipulatorPlant(arm), stjax.arm_super_twisting(arm)
    spec = _fold.fold_spec(plant, ctrl)[0]

    def n_eqns(fold):
        view = _fold._fold_arm(arm, fold, False)
        jx = jax.make_jaxpr(lambda q, qd, t: _rigid_body._forward_dynamics(view, list(q), list(qd), list(t)))(
            jnp.zeros((4, 8)), jnp.zeros((4, 8)), jnp.zeros((4, 8)))
        return len(jx.jaxpr.eqns)

    assert n_eqns(spec) < 0.75 * n_eqns(None)


def test_monte_carlo_folds_only_what_stays_constant(arm):
    """monte_carlo's engine options: the plant's part of the fold specification is dropped when plant_fn may move
    its parameters; fold=False is kept."""
    from stjax import montecarlo as mc

    plant, ctrl = stjax.ManipulatorPlant(arm), stjax.arm_super_twisting(arm)
    o = mc.engine_options("fast", plant, ctrl, None, {})
    assert o.fold[0] is not None and o.fold[1] is not None
    o = mc.engine_options("fast", plant, ctrl, lambda k, p: p, {})
    assert o.fold[0] is None and o.fold[1] is not None
    assert mc.engine_options("fast", plant, ctrl, None, {"fold": False}).fold is False
    assert not hasattr(mc.engine_options("generic", plant, ctrl, None, {}), "fold")
