# expect: 6:17 unknown feature 'nope'
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    x: obs[0] + nope
