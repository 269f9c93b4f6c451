"""The tuning library (stjax.tune.TuningProblem / tune / evaluate) on a problem that is no preset: every method,
the parameterisation and constraint, checkpoints (resume exact, another run refused), devices, and bad input.

Sizes are tiny (3 designs x 2 realisations x 30 ms) so that each compiled function is shared by the methods: the
gradient methods, CMA-ES at popsize 3 and random search in rounds of 3 all use one executable."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import stjax
import stjax.tune as st
from stjax.tune.objective import objective_from_metrics

H, DT, B = 0.03, 1e-3, 2
L_FAM = 900.0  # a per-joint bound the constraint asks the gains to certify (k2 > L and k1 > sqrt(k2 + L))


@pytest.fixture(scope="module")
def prob(arm):
    plant = stjax.ManipulatorPlant(arm, tau_max=np.full(4, 2.5))

    def controller(p, smooth_width=None):  # one k1, k2 for every joint, a slope per joint
        return stjax.arm_super_twisting(arm, k1=jnp.full(4, p["k1"]), k2=jnp.full(4, p["k2"]), slope=p["slope"],
                                        smooth_width=smooth_width)

    def constraint(p):  # Seeber-Horn for L_FAM: feasible where <= 0
        return jnp.stack([L_FAM - p["k2"], jnp.sqrt(p["k2"] + L_FAM) - p["k1"]])

    return st.TuningProblem(plant, stjax.arm_paper_task(arm), lambda k: stjax.random_phase_disturbance(k, 4),
                            controller, {"k1": 80.0, "k2": 2000.0, "slope": np.full(4, 5.0)}, horizon=H, dt=DT,
                            bounds={"slope": (0.5, 50.0)}, constraint=constraint, transient_s=0.01, name="custom-arm")


KW = dict(iterations=2, batch=B, key=jax.random.PRNGKey(3), progress=False)
OPTS = {"zo-adam": dict(n_pairs=1), "mixed": dict(n_pairs=1), "pathwise": dict(),
        "cma-es": dict(popsize=3), "random": dict(popsize=3)}


@pytest.fixture(scope="module")
def results(prob):
    out = {}
    for m in st.METHODS:
        out[m] = st.tune(prob, method=m, **KW, **OPTS[m])
    return out


@pytest.mark.parametrize("method", st.METHODS)
def test_every_method_tunes_a_custom_problem(results, prob, method):
    r = results[method]
    assert set(r.params) == {"k1", "k2", "slope"} and r.params["slope"].shape == (4,)
    assert np.all((r.params["slope"] > 0.5) & (r.params["slope"] < 50.0))  # the box holds by construction
    assert r.feasible and float(prob.violation({k: jnp.asarray(v) for k, v in r.params.items()})) == 0.0
    assert np.isfinite(r.objective) and r.history and all("objective" in h for h in r.history)
    assert r.rollouts > 0 and r.wall_time_s > 0 and isinstance(r.controller, type(prob.build(prob.params0)))
    t = r.timings
    assert "total" in t and t["total"]["xla_compilations"] >= 0 and all(
        "compile_s" in v and "run_s" in v for k, v in t.items() if k != "total")
    json.dumps({"history": r.history, "timings": t})  # reports can write them as they are


def test_methods_share_one_compiled_objective(results):
    """zo-adam compiled the objective of 3 designs x 2 realisations; CMA-ES (popsize 3), random search (2 rounds
    of 3) and mixed reused it, so none of them compiled an objective of its own."""
    assert results["zo-adam"].timings["zo-adam"]["n_compilations"] == 1
    for m in ("cma-es", "random"):
        assert results[m].timings.get(m, {}).get("n_compilations", 0) == 0, m
    assert results["mixed"].timings["mixed"]["n_compilations"] == 0  # the pathwise rows were compiled by pathwise


def test_random_search_is_the_best_of_its_candidates(prob, results):
    """Random search's rounds against its candidates redrawn here (the same draws: uniform in the box of half-width
    `radius` around the start, key fold_in(key, round)) and evaluated by the problem's shared executable on its one
    batch: its result is their argmin and its objective their minimum."""
    from stjax.tune.engine import batch_keys
    from stjax.tune.tuner import _objective_caller, _Timings

    r, key, radius = results["random"], KW["key"], 1.5  # the default radius
    raw0 = prob.raw0
    xs = [raw0[None] + jax.random.uniform(jax.random.fold_in(key, i), (3, raw0.size), raw0.dtype, -radius, radius)
          for i in range(KW["iterations"])]
    obj = _objective_caller(prob, 3, B, jax.devices()[:1], _Timings(), "check")
    f = np.concatenate([np.asarray(obj(x, batch_keys(key, 0, B))[0]) for x in xs])
    assert len(r.history) == KW["iterations"] and r.rollouts == f.size * B
    np.testing.assert_allclose(r.objective, f.min(), rtol=1e-12)
    np.testing.assert_allclose(r.history[0]["best"], f[:3].min(), rtol=1e-12)
    np.testing.assert_allclose(r.history[-1]["raw"], np.concatenate(xs)[int(np.argmin(f))], rtol=1e-12)


def test_objective_is_the_formula_with_the_constraint_penalty(prob):
    """The tuner's compiled objective (the executable the methods share: 3 designs x 2 realisations) against
    objective_from_metrics on the same rollouts, for a feasible and an infeasible design (k2 below L: penalty
    objective.constraint * (1 + violation))."""
    from stjax.tune.tuner import _objective_caller, _Timings

    good = prob.to_raw({"k1": 80.0, "k2": 2000.0, "slope": np.full(4, 5.0)})
    bad = prob.to_raw({"k1": 80.0, "k2": 500.0, "slope": np.full(4, 5.0)})
    raws, keys = jnp.stack([good, bad, good]), jax.random.split(jax.random.PRNGKey(0), B)
    f, aux = _objective_caller(prob, 3, B, jax.local_devices()[:1], _Timings(), "test")(raws, keys)
    m, s = jax.jit(prob.rollouts)(raws, keys)
    ref = np.asarray(objective_from_metrics(m, s, prob.objective.weights))
    viol = L_FAM - 500.0  # only k2 > L fails (sqrt(500 + 900) = 37.4 < 80)
    np.testing.assert_allclose(np.asarray(f), [ref[0], ref[1] + prob.objective.constraint * (1 + viol), ref[2]],
                               rtol=1e-12)
    np.testing.assert_allclose(np.asarray(aux["violation"]), [0.0, viol, 0.0])


def test_box_parameterisation_round_trip_and_transforms(rng):
    p0 = {"pos": np.array([2.0, 30.0]), "box": 0.5, "logbox": 3.0, "lin": np.array([-1.0, 0.0])}
    par = st.BoxParameterisation(p0, {"box": (-1.0, 1.0), "logbox": (1.0, 100.0)})
    assert par.kind == {"pos": "log", "box": "box", "logbox": "log-box", "lin": "linear"}
    raw = par.to_raw(p0)
    back = par.from_raw(jnp.asarray(raw))
    for k in p0:
        np.testing.assert_allclose(np.asarray(back[k]), p0[k], rtol=1e-12, atol=1e-12)
    r = rng.normal(0.0, 5.0, (200, raw.size))
    d = jax.vmap(par.from_raw)(jnp.asarray(r))
    assert np.all(np.asarray(d["pos"]) > 0) and np.all(np.abs(np.asarray(d["box"])) <= 1.0)
    assert np.all((np.asarray(d["logbox"]) >= 1.0) & (np.asarray(d["logbox"]) <= 100.0))
    # a unit raw step is a factor e on a log-scaled parameter
    np.testing.assert_allclose(float(par.from_raw(jnp.asarray(raw) + jnp.eye(raw.size)[0])["pos"][0]), 2.0 * np.e)


def test_evaluate_reports_the_held_out_statistics(prob, results):
    met = st.evaluate(prob, results["zo-adam"].params, n=4, key=jax.random.PRNGKey(9), horizon=0.05)
    for k in ("iae_mean", "iae_p95", "lost_tracking_rate", "chattering_index", "peak_torque", "saturation_fraction",
              "n_failed", "objective"):
        assert k in met and np.isfinite(met[k]), k
    assert met["n"] == 4 and met["backend"] == "fast" and met["peak_torque"] <= 2.5 + 1e-12
    # the held-out IAE is the simulate() IAE of the same realisations (monte_carlo: the disturbance from the first
    # of three keys split from fold_in(key, i))
    c = prob.build({k: jnp.asarray(v) for k, v in results["zo-adam"].params.items()})
    kd = [jax.random.split(jax.random.fold_in(jax.random.PRNGKey(9), i), 3)[0] for i in range(4)]
    iae = [float(jnp.sum(stjax.simulate(prob.plant, c, prob.task, prob.family(k), horizon=0.05, dt=DT,
                                        transient_s=0.01).metrics["iae_integral"])) for k in kd]
    np.testing.assert_allclose(met["iae_mean"], np.mean(iae), rtol=1e-9)


def test_checkpoint_resumes_exactly_and_refuses_another_run(prob, tmp_path, monkeypatch):
    full = st.tune(prob, method="zo-adam", n_pairs=1, **dict(KW, iterations=3))
    ck = tmp_path / "ck.npz"
    import stjax.tune.tuner as tuner

    calls = {"n": 0}
    real = tuner.save_checkpoint

    def interrupt_after_first(*a, **k):
        real(*a, **k)
        calls["n"] += 1
        if calls["n"] == 1:
            raise KeyboardInterrupt

    monkeypatch.setattr(tuner, "save_checkpoint", interrupt_after_first)
    with pytest.raises(KeyboardInterrupt):
        st.tune(prob, method="zo-adam", n_pairs=1, checkpoint=ck, **dict(KW, iterations=3))
    monkeypatch.setattr(tuner, "save_checkpoint", real)
    again = st.tune(prob, method="zo-adam", n_pairs=1, checkpoint=ck, **dict(KW, iterations=3))
    assert again.resumed_from == 1
    np.testing.assert_array_equal(again.raw, full.raw)  # bit for bit
    assert [h["objective"] for h in again.history] == [h["objective"] for h in full.history]
    with pytest.raises(ValueError, match="different tuning run"):
        st.tune(prob, method="zo-adam", n_pairs=1, checkpoint=ck, **dict(KW, iterations=3, batch=4))


def test_two_devices_give_the_one_device_result(prob):
    devs = jax.local_devices()
    assert len(devs) >= 2  # tests/conftest.py forces 4 CPU devices
    one = st.tune(prob, method="zo-adam", n_pairs=1, devices=devs[:1], **KW)
    two = st.tune(prob, method="zo-adam", n_pairs=1, devices=devs[:2], **KW)
    np.testing.assert_allclose(two.raw, one.raw, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([h["objective"] for h in two.history], [h["objective"] for h in one.history],
                               rtol=1e-12)


@pytest.mark.parametrize("kwargs, match", [
    (dict(bounds={"slope": (50.0, 0.5)}), "need lo < hi"),
    (dict(bounds={"slope": (6.0, 50.0)}), "not strictly inside"),
    (dict(bounds={"gain": (0.0, 1.0)}), "names no parameter"),
    (dict(horizon=0.0305), "must divide"),
    (dict(transient_s=0.05), "transient_s"),
    (dict(params0={"k1": np.nan}), "finite"),
    (dict(objective=st.Objective(cvar_alpha=1.5)), "cvar_alpha"),
])
def test_bad_problems_are_refused_with_one_line(arm, kwargs, match):
    plant = stjax.ManipulatorPlant(arm)
    base = dict(horizon=H, dt=DT)
    base.update({k: v for k, v in kwargs.items() if k in ("horizon", "dt", "bounds", "objective", "transient_s")})
    p0 = kwargs.get("params0", {"k1": 80.0, "k2": 2000.0, "slope": np.full(4, 5.0)})
    with pytest.raises(ValueError, match=match) as e:
        st.TuningProblem(plant, stjax.arm_paper_task(arm), lambda k: stjax.random_phase_disturbance(k, 4),
                         lambda p: None, p0, **base)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("kwargs, match", [
    (dict(method="adam"), "must be one of"), (dict(iterations=0), "iterations"), (dict(batch=-1), "batch"),
    (dict(sigma0=0.3), "does not apply"), (dict(learning_rate=-1.0), "learning_rate"), (dict(foo=1), "unknown option"),
])
def test_bad_tune_arguments_are_refused_before_anything_compiles(prob, kwargs, match):
    kw = dict(method="zo-adam", iterations=1, batch=B, key=jax.random.PRNGKey(0), progress=False)
    kw.update(kwargs)
    with pytest.raises(ValueError, match=match):
        st.tune(prob, **kw)


def test_presets_are_tuning_problems_with_certified_parameterisations():
    p = st.preset("arm-st")
    assert isinstance(p, st.TuningProblem) and p.name == "arm-st"
    L = p.info["L"]
    raws = jax.random.normal(jax.random.PRNGKey(0), (64, p.raw0.size)) * 3.0
    d = jax.vmap(p.parameterisation.from_raw)(raws)
    assert np.all(np.asarray(d["k2"]) > L) and np.all(np.asarray(d["k1"]) > np.sqrt(np.asarray(d["k2"]) + L))
    q = st.preset("arm-pdplus", {"torque_limit": 3.0})
    assert float(np.max(q.plant.tau_max)) == 3.0 and set(q.params0) == {"wn", "zeta", "kp", "kv"}
    with pytest.raises(ValueError, match="not defined"):
        st.preset("arm-xyz")


def test_cma_es_checkpoint_resumes(prob, tmp_path):
    """CMA-ES keeps pycma's own state in the checkpoint: a rerun continues from the last generation and ends where
    an uninterrupted run ends."""
    kw = dict(KW, iterations=2)
    full = st.tune(prob, method="cma-es", popsize=3, **kw)
    ck = tmp_path / "cma.npz"
    st.tune(prob, method="cma-es", popsize=3, checkpoint=ck, **dict(kw, iterations=2))
    again = st.tune(prob, method="cma-es", popsize=3, checkpoint=ck, **kw)
    assert again.resumed_from == 2
    np.testing.assert_array_equal(again.raw, full.raw)
    with pytest.raises(ValueError, match="different tuning run"):
        st.tune(prob, method="cma-es", popsize=3, checkpoint=ck, **dict(kw, iterations=3))
