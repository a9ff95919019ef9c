# expect: 6:11 rule 'a': 'info' cannot be read in rule expressions
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: info is None
    prefer: FIRE
