# The YAML twin of tests/knowfn/rules/pyknowledge.py (see test_rules_equivalence.py).
knowfn: 1
name: breakout-like
description: Follow the ball; never run into the walls.
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  import:
    - tests.knowfn.rules.pyknowledge:ball_x
    - tests.knowfn.rules.pyknowledge:paddle_width   # reads paddle_left/right from its module
  define:
    paddle_center: (paddle_left + paddle_right) / 2
rules:
  - name: serve
    when: ball_x is None
    prefer: FIRE
  - name: chase_left
    when: ball_x < paddle_left
    prefer: LEFT
    description: the ball is left of the paddle
    tags: [movement]
  - name: chase_right
    when: ball_x > paddle_right
    prefer: {RIGHT: 2, NOOP: 0.5}
    weight: 2
  - name: centred
    when: |
      abs(ball_x - paddle_center)
        <= paddle_width / 4
    prefer: [NOOP, FIRE]
    weight: 0.5
  - name: wall_left
    when: paddle_left <= 0
    forbid: [LEFT]
  - name: wall_right
    when: obs[2] >= 150
    allow: [RIGHT]
  - name: experimental
    enabled: false
    when: ball_x > 1000
    prefer: NOOP
