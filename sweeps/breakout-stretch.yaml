# Issue 15's point 5: the handover as whole stretches (JSRL: the tutor plays the first
# tau * L steps of each episode, the agent the rest) against the cpu preset's per-step coin,
# everything else the transfer defaults (docs/transfer.md, "The handover at 100k steps").
#   knowfn sweep sweeps/breakout-stretch.yaml
# Seeds 0 and 1 were run (2026-12-24); the coin's runs are sweeps/breakout.yaml's tutor.
knowfn-sweep: 1
name: "Breakout: the transfer defaults with the stretch handover"
env: breakout
steps: 100000
seeds: [0, 1]
preset: cpu
out: ../runs/experiment
variants:
  - name: tutor-stretch
    rules: ../rules/breakout.yaml
    set: {handover: stretch}
evaluation:
  episodes: 10
  epsilon: 0.05
  sticky: 0.25
  no_masks: true
  tutor_alone: true
