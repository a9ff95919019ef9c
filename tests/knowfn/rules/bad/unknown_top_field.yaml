# expect: 4:1 unknown field 'rule' — did you mean 'rules'?
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rule: []
