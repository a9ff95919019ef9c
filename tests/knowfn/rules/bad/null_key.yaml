# expect: 4:1 document: key null: keys must be names
knowfn: 1
actions: [NOOP, FIRE]
~: 3
