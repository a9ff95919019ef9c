# expect: 2:9 unsupported format version 2 (int): this knowfn reads version 1
knowfn: 2
actions: [NOOP, FIRE]
