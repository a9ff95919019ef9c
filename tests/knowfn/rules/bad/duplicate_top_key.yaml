# expect: 4:1 duplicate key 'actions'
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
actions: [A, B]
rules: []
