# expect: 3:10 YAML anchors (&acts)
knowfn: 1
actions: &acts [NOOP, FIRE]
rules: []
