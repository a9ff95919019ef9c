# expect: 6:5 features depend on each other in a cycle: a -> b -> c -> a
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    a: b + 1
    b: c * 2
    c: a - 1
