# expect: 6:21 rule 'a': exponent 1000 is too large
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs[0] ** 1000 > 0
    prefer: FIRE
