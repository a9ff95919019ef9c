# expect: 7:13 rule 'hex': number 0xffffffffffffffffff... is 100 characters long; numbers in rule files have at most 64
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: hex
    prefer: FIRE
    weight: 0xffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffffff
