# expect: 7:13 rule 'a': weight: expected greater than or equal to 0
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: FIRE
    weight: -1
