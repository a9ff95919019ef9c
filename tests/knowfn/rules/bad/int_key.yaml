# expect: 6:5 features.define: key 7 (int): keys must be names
knowfn: 1
actions: [NOOP, FIRE]
features:
  define:
    7: obs[0]
