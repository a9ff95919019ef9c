# expect: 7:12 rule 'a': allow: lists every action
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs[0] > 1
    allow: [NOOP, FIRE, RIGHT, LEFT]
