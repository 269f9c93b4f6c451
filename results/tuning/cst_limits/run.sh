#!/bin/bash
# arm-cst limit study: the conditioned and the plain super-twisting law, each tuned at the same torque limit
# (the default recipe otherwise: 60 ZO-Adam iterations, 16 x 2 s per batch), held out on the same 256
# realisations (key 1000) x 19 s. No CMA-ES / random search / hand grid here (the recipe's own run has them).
#   bash results/tuning/cst_limits/run.sh   (from the repository root; 2 CPU cores)
D=results/tuning/cst_limits
for lim in ${LIMITS:-1.6 1.7}; do
  uptime
  /usr/bin/time -f "lim $lim wall %e s, peak %M kB" stjax tune arm-cst --out $D/lim_$lim/run --config $D/lim_$lim/config.toml --no-progress
done
