# expect: 6:13 rule 'a': unknown action 'LFET' — did you mean 'LEFT'?
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: LFET
