# expect: 5:12 module 'tests.knowfn.rules.pyknowledge' has no 'bal_x' — did you mean 'ball_x'?
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  import: ['tests.knowfn.rules.pyknowledge:bal_x']
