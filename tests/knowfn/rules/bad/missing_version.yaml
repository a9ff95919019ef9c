# expect: 2:1 missing 'knowfn: 1'
actions: [NOOP, FIRE]
rules: []
