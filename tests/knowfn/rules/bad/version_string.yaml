# expect: 2:9 unsupported format version '1' (str)
knowfn: '1'
actions: [NOOP, FIRE]
