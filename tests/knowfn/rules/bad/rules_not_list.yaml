# expect: 4:8 rules: expected a valid list
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules: {a: 1}
