# expect: 6:23 rule 'a': unknown action 'RIHGT' — did you mean 'RIGHT'?
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: {LEFT: 1, RIHGT: 2}
