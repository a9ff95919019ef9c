# expect: 4:6 YAML syntax error: expected ',' or ']', but got ':'
knowfn: 1
actions: [NOOP, FIRE
rules: []
