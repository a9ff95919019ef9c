# expect: 7:13 rule 'a': weight: expected a valid number, got 'high' (str)
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: FIRE
    weight: high
