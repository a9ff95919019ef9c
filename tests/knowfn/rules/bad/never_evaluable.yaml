# expect: 10:11 rule 'whole_obs': the whole observation 'obs' cannot be used as a value
# expect: 13:11 rule 'obs_compared': the whole observation 'obs' cannot be used as a value
# expect: 16:20 rule 'text_vs_number': '<' compares the string 'a' with a number (obs[0])
# expect: 19:16 rule 'sqrt_negative': sqrt() of the negative constant -1 is not a real number
# expect: 22:25 rule 'equal_text': '==' compares the string 'x' with a number (obs[1] * 2): that is always False
knowfn: 1
actions: [left, right]
rules:
  - name: whole_obs
    when: obs
    prefer: left
  - name: obs_compared
    when: obs > 0
    prefer: left
  - name: text_vs_number
    when: obs[0] < "a"
    prefer: left
  - name: sqrt_negative
    when: sqrt(-1) > 0
    prefer: left
  - name: equal_text
    when: obs[1] * 2 == 'x'
    prefer: right
