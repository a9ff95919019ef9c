# expect: 6:13 rule 'a': lambda is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: '(lambda: 1)() == 1'
    prefer: FIRE
