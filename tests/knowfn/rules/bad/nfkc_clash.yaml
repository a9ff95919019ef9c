# expect: 8:5 inline feature 'ﬁ' is the same name as 'fi' (Python reads names NFKC-normalised)
knowfn: 1
actions: [NOOP, FIRE]
features:
  define:
    # 'ﬁ' (the ligature) is what Python reads as 'fi'
    fi: obs[0]
    ﬁ: obs[1]
