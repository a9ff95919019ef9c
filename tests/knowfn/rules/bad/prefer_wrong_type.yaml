# expect: 6:13 rule 'a': prefer: expected an action name, a list of action names, or a mapping {action: weight}, got 3 (int)
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: 3
