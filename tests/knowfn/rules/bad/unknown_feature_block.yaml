# expect: 8:18 rule 'a': unknown feature 'speed'
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: |
      obs[0] > 1 and
        obs[1] < speed
    prefer: FIRE
