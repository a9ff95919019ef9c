# expect: 5:5 rule '#1': missing required field 'name'
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - prefer: FIRE
