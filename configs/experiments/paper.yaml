# The paper's full matrix on the simulator (Tables I–V, docs/experiments.md): both target domains at
# the presets' default size (30 sequences × 25 frames each), both setups, all ten methods, three
# seeds, the ablations, the budget sweep with T = 10 and 30 ms added, and the τ × ε grid. Duration
# on 2 cores: see docs/results.md (tens of hours; it resumes where it stopped, so run it in pieces
# with --max-minutes).
name: paper
profile: quick
seeds: [0, 1, 2]
source:
  data: {preset: source, seed: 0, sequences: 40, frames: 25}
  epochs: 200
  setups: {setup1: 400, setup2: 1643}
cp:
  epochs: 20
  init_setup: setup2
  stages:
    - {lr: 0.002, steps: 1159}
    - {lr: 0.0005, steps: 1648}
    - {lr: 0.0001, steps: 1100}
domains:
  v2xsim: {preset: v2xsim, seed: 0}
  dair: {preset: dair, seed: 0}
setups: [setup1, setup2]
methods: [pretrained, adabn, st, sn, cpd, dota, cp4adaptation, lde, lde-full, upper-bound]
adapt: {epochs: 10, lr: 1.0e-5}
labels: {budget_ms: 300, tau: 0.25}
tables:
  label_quality: true
  ablation: true
  budgets_ms: [10, 30, 100, 300, 500]
  taus: [0.15, 0.25, 0.35]
  eps: [[0.95, 0.8], [1, 1]]
  lrs: [1.0e-5, 1.0e-4, 1.0e-3]   # issue 13: is LDE "hyperparameter-insensitive"? (val AP@0.5)
  focus_domain: v2xsim
  focus_setup: setup2
bootstrap: {replicates: 1000, seed: 0}
