# expect: 11:13 rule 'heavy': weight: 1e+308 (float) is above the largest weight, 1e+06
# expect: 14:23 rule 'split': prefer.FIRE: 1e+300 (float) is above the largest weight
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
rules:
  - name: light
    prefer: FIRE
    weight: 1000000
  - name: heavy
    prefer: NOOP
    weight: 1e308
  - name: split
    prefer:
      {NOOP: 1, FIRE: 1e300}
