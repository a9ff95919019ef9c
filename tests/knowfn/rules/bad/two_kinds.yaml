# expect: 8:5 rule 'a': a rule has exactly one of prefer, forbid or allow, got prefer and forbid
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs[0] > 1
    prefer: FIRE
    forbid: [LEFT]
