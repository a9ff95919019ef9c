# expect: 8:5 '__debug__': names starting and ending with '__' are reserved by Python
# expect: 9:5 '__class__': names starting and ending
# expect: 12:11 rule 'r': unknown feature '__debug__'
knowfn: 1
actions: [NOOP, FIRE]
features:
  define:
    __debug__: "1"
    __class__: "2"
rules:
  - name: r
    when: __debug__ > 0
    prefer: FIRE
