# expect: 7:5 inline feature 'ball_x' clashes with the imported feature
knowfn: 1
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  import: [tests.knowfn.rules.pyknowledge]
  define:
    ball_x: obs[0]
