# expect: 9:29 rule 'a': unknown feature 'paddle'
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    ball_x: obs[0]
rules:
  - name: a
    when: ball_x is None or paddle < 3
    prefer: FIRE
