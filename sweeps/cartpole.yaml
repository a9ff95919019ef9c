# A small sweep: the plain DQN against DQN + the CartPole hints, two seeds each.
#   knowfn sweep sweeps/cartpole.yaml            (about a minute on 2 cores)
knowfn-sweep: 1
name: cartpole
env: CartPole-v1
steps: 3000
seeds: 2
preset: classic
set:
  learning_starts: 500
  log_interval: 500
  checkpoint_interval: 1000
out: ../runs/sweeps/cartpole
variants:
  - name: plain
    tutor: false
  - name: tutor
    rules: ../rules/cartpole.yaml
    set:
      tau_decay_steps: 1500
evaluation:
  episodes: 5
  epsilon: 0.05
