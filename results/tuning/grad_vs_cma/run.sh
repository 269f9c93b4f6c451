#!/bin/bash
# Gradient (ZO-Adam) against CMA-ES at 1x and 3x the tuner's rollouts, and three ZO-Adam variants at the same
# 12480 rollouts; each held out on the same 256 realisations (key 1000) x 19 s as the default run.
#   bash results/tuning/grad_vs_cma/run.sh   (from the repository root; 2 CPU cores)
D=results/tuning/grad_vs_cma
for v in A_cma3x B_lr_final C_steep_start D_more_steps; do
  uptime
  /usr/bin/time -f "$v wall %e s, peak %M kB" stjax tune arm-st --out $D/$v/run --config $D/$v/config.toml --no-progress
done
# Eighth session: orthogonal directions (E), with a steep start and a slower decay (F, and F at seeds 1 and 2),
# one full orthogonal block per step (H), twice the smoothing radius (I), and the pathwise estimator on the
# smoothed law (G, 240 steps = 3840 rollouts).
for v in E_orthogonal F_orth_steep F_seed1 F_seed2 H_orth_block I_orth_sigma G_pathwise; do
  uptime
  /usr/bin/time -f "$v wall %e s, peak %M kB" stjax tune arm-st --out $D/$v/run --config $D/$v/config.toml --no-progress
done
