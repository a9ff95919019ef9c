# expect: 3:10 actions: expected at least 1 item(s), got an empty list
knowfn: 1
actions: []
