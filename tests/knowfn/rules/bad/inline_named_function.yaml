# expect: 6:5 'abs' is a built-in function
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    abs: obs[0]
