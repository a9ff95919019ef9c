# expect: 3:23 action 'FIRE' is listed twice (also at position 1)
knowfn: 1
actions: [NOOP, FIRE, FIRE]
