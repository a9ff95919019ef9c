# CartPole-v1 hints: push the cart under the falling pole; do not run off the track.
knowfn: 1
name: cartpole-hints
actions: [left, right]
features:
  define:                                   # inline features: expressions over obs and features
    angle: obs[2]
    falling: angle + 0.5 * obs[3]
rules:
  - name: push_under
    when: falling > 0
    prefer: right
  - name: push_under_left
    when: falling <= 0
    prefer: left
  - name: edge_right
    when: obs[0] > 2.0 and obs[1] > 0       # near the right edge and moving outward
    forbid: [right]
  - name: edge_left
    when: obs[0] < -2.0 and obs[1] < 0
    allow: [right]                          # an allow list forbids the rest
    enabled: false                          # kept in the file, validated, left out
