# expect: 6:21 rule 'a': unknown feature 'speed'
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: "obs[0] > speed"
    prefer: FIRE
