# expect: 6:12 rule 'a': ':=' (walrus) is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: (y := obs[0]) > 1
    prefer: FIRE
