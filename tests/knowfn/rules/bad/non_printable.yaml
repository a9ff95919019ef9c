# expect: 4:8 character '\x07' is not allowed
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
name: ab
