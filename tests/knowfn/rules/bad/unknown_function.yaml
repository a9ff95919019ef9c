# expect: 6:15 rule 'a': unknown function 'sqr' — did you mean 'sqrt'?
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: 1 < sqr(obs[0])
    prefer: FIRE
