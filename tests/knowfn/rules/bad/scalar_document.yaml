# expect: 2:1 a rule file must be a mapping (knowfn: 1, actions: [...], rules: [...]), got a string
just some text
