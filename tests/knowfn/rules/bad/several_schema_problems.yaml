# expect: 8:13 rule 'a': weight: expected a valid number, got 'x' (str)
# expect: 11:5 rule 'b': unknown field 'prefr' — did you mean 'prefer'?
# expect: 13:13 rule 'c': unknown action 'UP'
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    weight: x
    prefer: FIRE
  - name: b
    prefr: FIRE
  - name: c
    prefer: UP
