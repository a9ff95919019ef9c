# expect: 9:11 rule 'a': 'info' cannot be read in rule expressions: they read obs (obs[0], obs[1][2]) and the features (speed)
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    speed: obs[1]
rules:
  - name: a
    when: info["x"] > 0
    prefer: FIRE
