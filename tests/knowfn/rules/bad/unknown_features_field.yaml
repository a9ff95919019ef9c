# expect: 5:3 unknown field 'defines' — did you mean 'define'?
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  defines:
    x: obs[0]
