# The paper's tutoring on Breakout with one change each: the tau schedules and the margin loss
# (the 40k-step experiment before the knowledge transfer, docs/experiment/results.md).
#   knowfn sweep sweeps/breakout-schedules.yaml
# Each run: ~1 core for the loop plus its forked update process (counted: 2 cores per run).
knowfn-sweep: 1
name: "Breakout: the paper's tutoring, tau schedules and margin loss"
env: breakout
steps: 40000
seeds: 3
preset: cpu
out: ../runs/schedules
variants:
  - name: plain
    tutor: false
  - name: tutor-paper                  # linear tau, per-step coin flip, no transfer
    rules: ../rules/breakout.yaml
    set: {imitation: 0, n_step: 1, pretrain_updates: 0, handover: coin}
  - name: tutor-uncertainty
    rules: ../rules/breakout.yaml
    seeds: 2
    set: {imitation: 0, n_step: 1, pretrain_updates: 0, handover: coin,
          tau_schedule: uncertainty}
  - name: tutor-performance
    rules: ../rules/breakout.yaml
    seeds: 2
    set: {imitation: 0, n_step: 1, pretrain_updates: 0, handover: coin,
          tau_schedule: performance}
  - name: tutor-margin
    rules: ../rules/breakout.yaml
    seeds: 2
    set: {imitation: 0, n_step: 1, pretrain_updates: 0, handover: coin, margin_loss: 1.0}
evaluation:
  episodes: 10
  epsilon: 0.05
  sticky: 0.25
  no_masks: true
  tutor_alone: true
