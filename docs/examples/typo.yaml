# A rule file with two typos, for docs/rules.md's `knowfn check` example.
knowfn: 1
name: typo
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  import: [envs_breakout.features]
rules:
  - name: serve
    when: ball_x is None
    prefer: FIRE
  - name: chase_left
    when: bal_x < paddle_left
    prefer: LFET
