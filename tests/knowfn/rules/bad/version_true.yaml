# expect: 2:9 unsupported format version True (bool)
knowfn: true
actions: [NOOP, FIRE]
