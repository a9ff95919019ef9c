# expect: 6:12 rule 'a': an f-string is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: "f'{obs}' == 'x'"
    prefer: FIRE
