"""The benchmark plans (benchmarks/plans.py) against what the runner and the engines accept, without compiling:
every job's kind has a job function, every backend an engine, and every engine option a job sets is a field of
that engine's typed options (``stjax.engines.options_for`` would silently drop an unknown one)."""

import dataclasses

import pytest

import stjax
from benchmarks import plans, run, throughput
from stjax import engines


@pytest.mark.parametrize("quick,gpu", [(True, False), (False, True), (False, False)])
def test_every_planned_job_maps_onto_the_runner_and_an_engine(quick, gpu):
    jobs = plans.plan(quick, gpu)
    assert jobs and all(j["kind"] in run.JOBS for j in jobs)
    arm = stjax.anthropomorphic_arm()
    ctrl = stjax.arm_super_twisting(arm)
    for job in (j for j in jobs if j["kind"] == "throughput"):
        engine = throughput.ENGINE_OF_BACKEND[job["backend"]]
        assert engine in engines.ENGINES
        opts = throughput.chunk_options(job, engine, {"dt": 1e-3})
        assert opts["horizon"] == pytest.approx(job["steps"] * 1e-3)
        fields = {f.name for f in dataclasses.fields(engines.ENGINES[engine].OPTIONS)}
        engine_keys = set(opts) - {"dt", "horizon"}
        assert engine_keys <= fields, (job, engine_keys - fields)
        typed = engines.options_for(engine, ctrl, **opts)
        assert all(getattr(typed, k) == opts[k] for k in engine_keys), job


def test_plans_are_fresh_lists():
    """The runner pops keys off its jobs (``timeout``): each call must hand out new dicts."""
    a, b = plans.plan(False, True), plans.plan(False, True)
    assert a == b and all(x is not y for x, y in zip(a, b))
