# expect: 6:5 feature names must be identifiers
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    ball-x: obs[0]
