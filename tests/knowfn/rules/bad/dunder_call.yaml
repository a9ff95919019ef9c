# expect: 6:11 rule 'a': attribute access (x.y) is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: __import__('os').system('true')
    prefer: FIRE
