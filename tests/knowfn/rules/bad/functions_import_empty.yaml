# expect: 5:12 'tests.knowfn.rules.nothing_here' holds no knowfn.KnowledgeFunction
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
functions:
  import: [tests.knowfn.rules.nothing_here]
