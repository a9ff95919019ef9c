# expect: 3:10 YAML tag '!!set' is not allowed
knowfn: 1
actions: !!set {NOOP, FIRE}
