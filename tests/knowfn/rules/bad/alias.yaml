# expect: 6:13 YAML aliases (*x)
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: *x
