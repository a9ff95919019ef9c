# expect: 8:5 rule 'wall': weight: a constrain has no weight
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: wall
    when: obs[0] <= 0
    forbid: [LEFT]
    weight: 3
