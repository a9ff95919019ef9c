# expect: 5:12 cannot import module 'no_such_pkg.features' (ModuleNotFoundError
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  import: [no_such_pkg.features]
