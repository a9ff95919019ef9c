# expect: 5:5 rule 'a': a rule needs one of prefer (a guide), forbid or allow
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: obs[0] > 1
