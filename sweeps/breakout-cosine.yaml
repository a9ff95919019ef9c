# Issue 15's handover dip: the cpu preset's transfer and per-step coin, with tau decaying on a
# cosine (linear's budget, a flat arrival at 0: over the 10% of steps before tau reaches 0 the
# tutor acts on ~3% of them, linear's ~10%) instead of linearly (docs/experiment.md, "The
# handover: the coin stays").
#   knowfn sweep sweeps/breakout-cosine.yaml
# Seeds 0 and 1 were run (2026-12-24); the linear tau's runs are sweeps/breakout.yaml's tutor.
knowfn-sweep: 1
name: "Breakout: the transfer defaults with a cosine tau"
env: breakout
steps: 100000
seeds: [0, 1]
preset: cpu
out: ../runs/experiment
variants:
  - name: tutor-cosine
    rules: ../rules/breakout.yaml
    set: {tau_schedule: cosine}
evaluation:
  episodes: 10
  epsilon: 0.05
  sticky: 0.25
  no_masks: true
  tutor_alone: true
