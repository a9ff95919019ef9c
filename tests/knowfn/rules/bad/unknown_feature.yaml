# expect: 9:11 rule 'a': unknown feature 'bal_x' — did you mean 'ball_x'?
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    ball_x: obs[0]
rules:
  - name: a
    when: bal_x > 3
    prefer: FIRE
