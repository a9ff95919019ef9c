# expect: 6:20 rule 'a': unknown action 'UP'
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    forbid: [LEFT, UP]
