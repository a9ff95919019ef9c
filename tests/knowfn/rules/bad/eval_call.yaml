# expect: 6:11 rule 'a': unknown function 'eval'
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: eval('1') == 1
    prefer: FIRE
