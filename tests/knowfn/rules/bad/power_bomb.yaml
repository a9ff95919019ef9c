# expect: 6:14 rule 'a': the exponent of '**' must be a constant
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: 9**9**9 > 0
    prefer: FIRE
