# expect: 7:11 rule 'a': duplicate rule name 'a' (also at line 5)
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: FIRE
  - name: a
    prefer: LEFT
