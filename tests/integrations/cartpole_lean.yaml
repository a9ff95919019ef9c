# CartPole-v1 rules for the integration tests: push under the falling pole, and a constrain
# that binds often (about one state in six): never push left while the pole leans right.
knowfn: 1
name: cartpole-lean
actions: [left, right]
features:
  define:
    falling: obs[2] + 0.5 * obs[3]
rules:
  - name: push_under_right
    when: falling > 0
    prefer: right
  - name: push_under_left
    when: falling <= 0
    prefer: left
  - name: no_left_leaning_right
    when: obs[2] > 0.02
    forbid: [left]
