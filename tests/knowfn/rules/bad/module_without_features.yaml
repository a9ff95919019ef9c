# expect: 5:12 'tests.knowfn.rules.nothing_here' defines no knowfn.Feature
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  import: [tests.knowfn.rules.nothing_here]
