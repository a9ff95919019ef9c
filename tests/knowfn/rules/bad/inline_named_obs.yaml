# expect: 6:5 'obs' is reserved
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    obs: 3
