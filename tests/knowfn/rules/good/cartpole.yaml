# CartPole-v1 from the observation alone: obs = [x, x_dot, theta, theta_dot].
knowfn: 1
name: cartpole
actions: [LEFT, RIGHT]
features:
  define:
    angle: obs[2]
    spin: obs[3]
    falling: angle + 0.5 * spin        # where the pole is heading
    near_edge: abs(obs[0]) > 2.0
rules:
  - name: push_under
    when: falling > 0
    prefer: RIGHT
  - name: push_under_left
    when: falling <= 0
    prefer: LEFT
  - name: stay_on_track
    when: near_edge and obs[0] * obs[1] > 0 and abs(angle) < 0.05
    prefer: {LEFT: 1, RIGHT: 0}
    weight: 0.5
    description: drifting off the track with the pole upright - brake
