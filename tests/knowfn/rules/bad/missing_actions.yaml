# expect: 2:1 missing required field 'actions'
knowfn: 1
rules: []
