# expect: 6:18 rule 'a': a comprehension is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: max(1, [x for x in obs]) > 0
    prefer: FIRE
