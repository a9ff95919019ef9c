# expect: 7:14 rule 'a': enabled: expected a valid boolean, got 'yes' (str)
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: FIRE
    enabled: yes
