# expect: 6:15 rule 'a': obs can only be indexed with constant integers
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs[obs[0]] > 1
    prefer: FIRE
