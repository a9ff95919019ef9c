# expect: 7:5 rule 'a': unknown field 'wieght' — did you mean 'weight'?
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: FIRE
    wieght: 2
