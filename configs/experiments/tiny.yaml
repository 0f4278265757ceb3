# The smallest complete experiment: every table, every method, two domains and setups, on a few
# simulated frames and the tiny profile. CI runs it end to end (tests/cli/nn_experiment_smoke.sh);
# its numbers mean nothing.
name: tiny
profile: tiny
seeds: [0]
source:
  data: {preset: source, seed: 0, sequences: 2, frames: 2}
  epochs: 10
  setups: {setup1: 2, setup2: 4}
cp:
  epochs: 10
  init_setup: setup2
  stages:
    - {lr: 0.002, steps: 2}
    - {lr: 0.0005, steps: 2}
domains:
  v2xsim: {preset: v2xsim, seed: 0, sequences: 20, frames: 1}
  dair: {preset: dair, seed: 0, sequences: 10, frames: 1}
setups: [setup1, setup2]
methods: [pretrained, adabn, st, sn, cpd, dota, cp4adaptation, lde, lde-full, upper-bound]
adapt: {epochs: 2, lr: 0.0001}
labels: {budget_ms: 300, tau: 0.25}
tables:
  budgets_ms: [10, 300]
  taus: [0.25, 0.35]
  eps: [[0.95, 0.8], [1, 1]]
  lrs: [0.0001, 0.001]
bootstrap: {replicates: 200, seed: 0}
