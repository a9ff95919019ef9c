# expect: 4:1 a rule file holds one YAML document
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
---
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
