# expect: 8:5 rule 'serve': when: has no value (YAML reads an empty value as null)
# expect: 11:5 rule 'hold': prefer: has no value
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: serve
    prefer: FIRE
    when:
  - name: hold
    when: obs[0] > 0
    prefer:
    forbid: [LEFT]
