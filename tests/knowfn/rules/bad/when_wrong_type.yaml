# expect: 6:11 rule 'a': when: expected an expression
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: 3
    prefer: FIRE
