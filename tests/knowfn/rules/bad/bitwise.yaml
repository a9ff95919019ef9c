# expect: 6:11 rule 'a': operator '&' (use 'and') is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs[0] & obs[1]
    prefer: FIRE
