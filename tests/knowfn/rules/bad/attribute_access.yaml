# expect: 6:11 rule 'a': attribute access (x.y) is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs.__class__ is None
    prefer: FIRE
