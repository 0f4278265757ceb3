# The smallest experiment with a kill -9 worth of stages (15: data, source, CP, labels, adaptation,
# evaluation) on the tiny profile: tests/cli/nn_experiment_smoke.sh, nn_experiment_slurm.sh and
# nn_slurm_real.sh. Its numbers mean nothing.
name: mini
profile: tiny
seeds: [0]
source:
  data: {preset: source, seed: 0, sequences: 2, frames: 2}
  epochs: 10
  setups: {setup2: 6}
cp:
  epochs: 10
  stages: [{lr: 0.002, steps: 4}]
domains:
  v2xsim: {preset: v2xsim, seed: 0, sequences: 10, frames: 2}
methods: [pretrained, st, lde, upper-bound]
adapt: {epochs: 3, lr: 0.0001}
tables: {ablation: false, budgets_ms: [], taus: []}
bootstrap: {replicates: 50}
