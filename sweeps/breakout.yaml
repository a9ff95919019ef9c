# The paper's experiment with issue 15's variants (docs/experiment.md): plain DQN against DQN +
# tutor on Breakout, 3 seeds, 100k steps each, the cpu preset (Table 1 scaled to the steps).
#   knowfn sweep sweeps/breakout.yaml --publish docs/experiment/100k
# Each run: ~1 core for the loop plus its forked update process (counted: 2 cores per run).
# The paper's own protocol (Table 1, 1.75M steps): steps: 1750000 and preset: paper.
knowfn-sweep: 1
name: "Breakout: DQN vs DQN + Tutor4RL"
env: breakout
steps: 100000
seeds: 3
preset: cpu
out: ../runs/experiment
variants:
  - name: plain
    tutor: false
  - name: tutor-paper                  # the paper's tutoring and nothing else
    rules: ../rules/breakout.yaml
    set: {imitation: 0, n_step: 1, pretrain_updates: 0, handover: coin}
  - name: tutor                        # the transfer defaults (issue 15)
    rules: ../rules/breakout.yaml
  - name: follower                     # the same defaults, a deliberately imperfect tutor
    rules: ../rules/breakout-follower.yaml
evaluation:
  episodes: 10
  epsilon: 0.05
  sticky: 0.25                         # also under sticky actions (ALE repeat_action_probability)
  no_masks: true
  tutor_alone: true
