# expect: 8:13 rule 'a': unknown action 'JUMP'
# expect: 10:11 rule 'b': unknown feature 'ballx'
# expect: 12:11 rule 'a': duplicate rule name 'a' (also at line 7)
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: a
    prefer: JUMP
  - name: b
    when: ballx > 1
    prefer: FIRE
  - name: a
    prefer: LEFT
