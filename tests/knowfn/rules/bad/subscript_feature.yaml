# expect: 9:11 rule 'a': only obs can be indexed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    v: obs[0]
rules:
  - name: a
    when: v[0] > 1
    prefer: FIRE
