# expect: 6:5 features depend on each other in a cycle: x -> x
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    x: x + 1
