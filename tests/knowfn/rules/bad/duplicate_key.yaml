# expect: 8:5 duplicate key 'weight' (first at line 7)
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: FIRE
    weight: 1
    weight: 2
