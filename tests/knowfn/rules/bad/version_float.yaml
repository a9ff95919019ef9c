# expect: 2:9 unsupported format version 1.0 (float)
knowfn: 1.0
actions: [NOOP, FIRE]
