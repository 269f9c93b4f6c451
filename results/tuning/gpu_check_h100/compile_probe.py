import sys, time
import jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
import stjax.tune as st
from stjax.tune.engine import batch_keys

p = st.preset("arm-st")
print("sim options", {k: v for k, v in p.simulate_options.items() if k != "x0"}, "horizon", p.horizon, flush=True)
P = p.raw0.shape[0]
keys = batch_keys(jax.random.PRNGKey(0), 0, 1024)
wv = p.weight_vector()

def t(name, fn, *args):
    t0 = time.perf_counter(); lo = jax.jit(fn).lower(*args); t1 = time.perf_counter(); c = lo.compile()
    t2 = time.perf_counter(); jax.block_until_ready(c(*args)); t3 = time.perf_counter()
    print(f"{name:40s} lower {t1-t0:6.1f} s  compile {t2-t1:6.1f} s  run {t3-t2:6.2f} s", flush=True)

which = sys.argv[1:] or ["family", "violation", "rollouts13", "rollouts1", "generic13"]
r13 = jnp.zeros((13, P)); r1 = jnp.zeros((1, P))
for w in which:
    if w == "family":
        t("family vmap", lambda k: jax.vmap(p.family)(k), keys)
    if w == "violation":
        t("violation", lambda r: jax.vmap(lambda x: p.violation(p.parameterisation.from_raw(x)))(r), r13)
    if w == "rollouts13":
        t("rollouts 13x1024 (problem backend)", lambda r, k: p.rollouts(r, k), r13, keys)
    if w == "rollouts1":
        t("rollouts 1x1024 (problem backend)", lambda r, k: p.rollouts(r, k), r1, keys)
    if w == "short":
        t("rollouts 13x1024 horizon 0.1", lambda r, k: p.rollouts(r, k, horizon=0.1), r13, keys)
    if w == "classic":
        from stjax.engines import Exponent
        qc = p.replace(exponent=Exponent.CLASSIC)
        t("rollouts 13x1024 h0.1 exponent CLASSIC", lambda r, k: qc.rollouts(r, k, horizon=0.1), r13, keys)
    if w == "objective":
        t("objective 13x1024", lambda r, k, w_: p.objective_values(r, k, w_), r13, keys, wv)
    if w == "generic13":
        q = p.replace(backend="generic") if hasattr(p, "replace") else None
        t("rollouts 13x1024 generic", lambda r, k: q.rollouts(r, k), r13, keys)
