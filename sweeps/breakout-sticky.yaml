# Training under sticky actions (Machado et al. 2018), issue 15's follower variant: does an
# agent trained on the deterministic paper env fail under sticky actions because it learned
# trajectories rather than reactions? (docs/experiment.md)
#   knowfn sweep sweeps/breakout-sticky.yaml
# The evaluations are sweeps/breakout.yaml's: @det plays the deterministic env (--sticky 0,
# since these runs trained under sticky actions), @sticky under 0.25.
knowfn-sweep: 1
name: "Breakout: the follower-taught agent trained under sticky actions"
env: breakout
steps: 100000
seeds: 3
preset: cpu
out: ../runs/experiment
variants:
  - name: follower-sticky              # sweeps/breakout.yaml's follower, trained sticky
    rules: ../rules/breakout-follower.yaml
    env_args: {sticky_actions: 0.25}
evaluation:
  episodes: 10
  epsilon: 0.05
  sticky: 0.25
  no_masks: true
  tutor_alone: true
