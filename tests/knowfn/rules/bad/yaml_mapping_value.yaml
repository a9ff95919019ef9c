# expect: 5:12 YAML syntax error: mapping values are not allowed here
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a: b
    prefer: FIRE
