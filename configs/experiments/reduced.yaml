# Issue 13's acceptance matrix sized for one 2-core session (≈ 1.5 h): Tables I and II on both
# target domains, Table III and the learning-rate table (L) on v2xsim, setup 2 (the shipped
# detector) and the shipped CP teacher, one seed. Both domains are reduced as in the demo:
# 60 sequences × 3 frames each (144 adaptation, 18 val and 18 test frames in 6 sequences per
# domain; the presets' default is 30 × 25). The same for every method: nothing here is tuned.
# configs/experiments/paper.yaml is the full matrix (tens of hours on 2 cores).
name: reduced
profile: quick
seeds: [0]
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
  v2xsim: {preset: v2xsim, seed: 0, sequences: 60, frames: 3}
  dair: {preset: dair, seed: 0, sequences: 60, frames: 3}
setups: [setup2]
methods: [pretrained, adabn, st, sn, cpd, dota, cp4adaptation, lde, lde-full, upper-bound]
adapt: {epochs: 10, lr: 1.0e-5}
labels: {budget_ms: 300, tau: 0.25}
tables:
  label_quality: true
  ablation: true
  budgets_ms: []
  taus: []
  lrs: [1.0e-5, 1.0e-4, 1.0e-3]
  focus_domain: v2xsim
  focus_setup: setup2
bootstrap: {replicates: 1000, seed: 0}
