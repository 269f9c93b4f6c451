"""The benchmark plans: ``quick`` (< 3 min on 2 CPU cores), ``gpu`` (one GPU, in order of importance: a run stops
launching jobs at its deadline) and the full CPU plan. A job is a dict: ``kind`` (throughput, numpy, grad, fulltask),
``loop`` (``"exo"``; the arm's otherwise), ``backend``, ``dtype``, its sizes and limits."""

from __future__ import annotations

VW512 = {"xla_cpu_prefer_vector_width": 512}


def plan(quick: bool, gpu: bool) -> list[dict]:
    if quick:
        return [
            dict(kind="throughput", backend="jax-fast", dtype="float64", batches=[1, 64, 1024], steps=200),
            dict(kind="throughput", backend="jax", dtype="float64", batches=[1024], steps=100, stop_after_s=30),
            dict(kind="numpy", backend="numpy-loop", dtype="float64", batch=1, steps=200),
            dict(kind="numpy", backend="pinocchio-loop", dtype="float64", batch=8, steps=200),
            dict(kind="throughput", loop="exo", backend="jax", dtype="float64", batches=[1024], steps=100,
                 stop_after_s=15),
            dict(kind="numpy", loop="exo", backend="numpy-loop", dtype="float64", batch=1, steps=500),
        ]
    if gpu:
        # In order of importance: the run stops launching jobs at --deadline.
        return [
            # (each batch size is a compile of 30-60 s: the target sizes first, the small batches later)
            dict(kind="throughput", backend="jax-pallas", dtype="float32", batches=[2 ** 17, 2 ** 20],
                 steps=200, flops=True, flops_batch=2 ** 17, stop_after_s=30, rep_budget_s=3),
            dict(kind="throughput", backend="jax-pallas", dtype="float64", batches=[2 ** 20], steps=200,
                 flops=True, flops_batch=2 ** 20, stop_after_s=30, rep_budget_s=3),
            dict(kind="fulltask", dtype="float32", n=1_000_000),
            dict(kind="throughput", backend="jax-pallas", dtype="float32", batches=[2 ** 10, 2 ** 14],
                 steps=200, stop_after_s=30, rep_budget_s=3),
            dict(kind="throughput", backend="jax-pallas", dtype="float64", batches=[2 ** 14], steps=200,
                 stop_after_s=30, rep_budget_s=3),
            dict(kind="throughput", backend="jax-fast", dtype="float32", batches=[2 ** 17, 2 ** 20], steps=200,
                 stop_after_s=30, rep_budget_s=3),
            dict(kind="grad", dtype="float32", batch=2 ** 14, steps=200, remat=20, rep_budget_s=3),
            dict(kind="numpy", backend="numpy-loop", dtype="float64", batch=1, steps=200),
            dict(kind="fulltask", dtype="float64", n=1_000_000),
            dict(kind="throughput", backend="jax-fast", dtype="float64", batches=[2 ** 14, 2 ** 20], steps=200,
                 stop_after_s=30, rep_budget_s=3),
            dict(kind="throughput", backend="jax", dtype="float32", batches=[2 ** 14, 2 ** 17], steps=200,
                 stop_after_s=20, rep_budget_s=3),
            dict(kind="throughput", backend="jax-fast", dtype="float32", batches=[2 ** 14, 2 ** 20], steps=200,
                 materialize=False, stop_after_s=30, rep_budget_s=3, timeout=150),
            dict(kind="throughput", loop="exo", backend="jax", dtype="float32", batches=[2 ** 14, 2 ** 17],
                 steps=200, flops=True, flops_batch=2 ** 14, stop_after_s=20, rep_budget_s=3),
            dict(kind="throughput", loop="exo", backend="jax", dtype="float64", batches=[2 ** 14, 2 ** 17],
                 steps=200, stop_after_s=20, rep_budget_s=3),
            dict(kind="grad", loop="exo", dtype="float32", batch=2 ** 14, steps=200, rep_budget_s=3),
        ]
    return [
        dict(kind="throughput", backend="jax-fast", dtype="float64", batches=[1, 16, 256, 1024, 4096, 16384],
             steps=200, flops=True, flops_batch=1024),
        dict(kind="throughput", backend="jax-fast", dtype="float32", batches=[1, 256, 1024, 16384],
             steps=200, flops=True, flops_batch=1024),
        # The 2-core targets: one forced host device per core (XLA:CPU does not spread these fusions over cores);
        # without compile options, and with monte_carlo's default on AVX-512 (512-bit vectors; nothing depends on it).
        dict(kind="throughput", backend="jax-fast", dtype="float64", batches=[1024, 4096], steps=200, devices=2,
             compiler_options={}),
        dict(kind="throughput", backend="jax-fast", dtype="float32", batches=[1024, 4096], steps=200, devices=2,
             compiler_options={}),
        dict(kind="throughput", backend="jax-fast", dtype="float64", batches=[1024], steps=200, devices=2,
             compiler_options=VW512),
        dict(kind="throughput", backend="jax-fast", dtype="float32", batches=[1024], steps=200, devices=2,
             compiler_options=VW512),
        dict(kind="numpy", backend="numpy-loop", dtype="float64", batch=2, steps=200),
        dict(kind="numpy", backend="pinocchio-loop", dtype="float64", batch=8, steps=200),
        dict(kind="fulltask", dtype="float32", n=10_000, devices=2),
        dict(kind="fulltask", dtype="float64", n=10_000, devices=2),
        dict(kind="throughput", backend="jax", dtype="float64", batches=[1, 256, 1024], steps=200,
             flops=True, flops_batch=256, stop_after_s=15),
        dict(kind="throughput", backend="jax", dtype="float32", batches=[1024], steps=200, stop_after_s=15),
        dict(kind="grad", dtype="float64", batch=256, steps=200, remat=20),
        dict(kind="throughput", backend="mjx", dtype="float64", batches=[64], steps=100),
        # The exoskeleton's ISTSMC loop (general engine), its gradient and its NumPy loop.
        dict(kind="throughput", loop="exo", backend="jax", dtype="float64", batches=[1, 256, 1024, 4096],
             steps=200, flops=True, flops_batch=256, stop_after_s=15),
        dict(kind="throughput", loop="exo", backend="jax", dtype="float32", batches=[1024], steps=200,
             stop_after_s=15),
        dict(kind="throughput", loop="exo", backend="jax", dtype="float64", batches=[1024], steps=200, devices=2),
        dict(kind="grad", loop="exo", dtype="float64", batch=256, steps=200),
        dict(kind="numpy", loop="exo", backend="numpy-loop", dtype="float64", batch=2, steps=1000),
    ]
