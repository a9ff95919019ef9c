# expect: 7:13 rule 'a': weight: expected a finite number
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: FIRE
    weight: .inf
