# expect: 1:1 empty rule file

