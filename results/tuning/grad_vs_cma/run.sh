#!/bin/bash
# Gradient (ZO-Adam) against CMA-ES at 1x and 3x the tuner's rollouts, and three ZO-Adam variants at the same
# 12480 rollouts; each held out on the same 256 realisations (key 1000) x 19 s as the default run.
#   bash results/tuning/grad_vs_cma/run.sh   (from the repository root; 2 CPU cores)
D=results/tuning/grad_vs_cma
for v in A_cma3x B_lr_final C_steep_start D_more_steps; do
  uptime
  /usr/bin/time -f "$v wall %e s, peak %M kB" stjax tune arm-st --out $D/$v/run --config $D/$v/config.toml --no-progress
done
