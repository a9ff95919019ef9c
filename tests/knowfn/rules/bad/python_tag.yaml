# expect: 6:13 YAML tag '!!python/object/apply:os.system' is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: !!python/object/apply:os.system [echo hi]
