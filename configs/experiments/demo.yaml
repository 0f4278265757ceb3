# The README's main job: Table I for v2xsim · setup 2 with the shipped models (models/, see
# docs/models.md), on a reduced v2xsim domain: 60 sequences × 3 frames (144 adaptation frames,
# 18 val, 18 test in 6 sequences each — the preset's default is 30 × 25). Nothing is trained but the adaptation runs;
# about 10 minutes on 2 cores. configs/experiments/paper.yaml is the full matrix.
name: demo
profile: quick
seeds: [0]
source:
  # How the shipped source detector was trained (docs/models.md); the runner uses models/ when
  # this matches its recorded recipe and trains its own otherwise.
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
  v2xsim: {preset: v2xsim, seed: 0, sequences: 60, frames: 3}
setups: [setup2]
methods: [pretrained, st, cp4adaptation, lde, lde-full, upper-bound]
adapt: {epochs: 10, lr: 1.0e-5}
labels: {budget_ms: 300, tau: 0.25}
tables:
  label_quality: true
  ablation: false
  budgets_ms: []
  taus: []
bootstrap: {replicates: 1000, seed: 0}
