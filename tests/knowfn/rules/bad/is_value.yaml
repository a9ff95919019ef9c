# expect: 6:11 rule 'a': 'is' / 'is not' only compare with None
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs[0] is 3
    prefer: FIRE
