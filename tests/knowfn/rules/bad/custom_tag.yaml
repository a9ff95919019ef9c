# expect: 5:11 YAML tag '!env' is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: !env RULE_NAME
    prefer: FIRE
