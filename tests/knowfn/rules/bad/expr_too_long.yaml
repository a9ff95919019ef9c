# expect: 6:11 rule 'a': expression is 523 characters long, the limit is 500
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] + obs[0] > 1
    prefer: FIRE
