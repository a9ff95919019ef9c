# expect: 7:13 rule 'a': arithmetic on strings is not allowed
# ('ab' + 'cd') * 10000 * 10000 * 100 would ask for a 40 GB string at the first advise.
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    when: "('ab' + 'cd') * 10000 * 10000 * 100 == 'x'"
    prefer: FIRE
