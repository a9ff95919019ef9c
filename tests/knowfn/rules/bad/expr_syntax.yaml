# expect: 6:18 rule 'a': invalid expression
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs[0] = 3
    prefer: FIRE
