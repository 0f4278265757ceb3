# Issue 14's minimum acceptance sized for one 2-core session: Tables I, II and IV on v2xsim with
# three seeds, setup 2 (the shipped detector) and the shipped CP teacher. The domain is reduced as
# in reduced.yaml (60 sequences × 3 frames: 144 adaptation, 18 val, 18 test frames); its seed-0
# stages are the same stages as reduced.yaml's (same keys), so a store that ran reduced.yaml
# recomputes only seeds 1 and 2 and the budget sweep. A seed varies the fine-tuning (its shuffling,
# augmentation and the random sharing policy), not the data or the teacher. Nothing here is tuned.
name: v2xsim-seeds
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
  v2xsim: {preset: v2xsim, seed: 0, sequences: 60, frames: 3}
setups: [setup2]
methods: [pretrained, adabn, st, sn, cpd, dota, cp4adaptation, lde, lde-full, upper-bound]
adapt: {epochs: 10, lr: 1.0e-5}
labels: {budget_ms: 300, tau: 0.25}
tables:
  label_quality: true
  ablation: false
  budgets_ms: [10, 30, 100, 300, 500]
  taus: []
  lrs: []
  focus_domain: v2xsim
  focus_setup: setup2
bootstrap: {replicates: 1000, seed: 0}
