# expect: 6:12 rule 'a': arithmetic on strings is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: "'a' * 1000000000 == 'a'"
    prefer: FIRE
