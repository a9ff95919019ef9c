knowfn: 1
name: breakout
description: >
  The paper's Breakout knowledge (Tutor4RL, Listing 1) plus a landing-point guide and the
  wall constrain; the same knowledge as envs_breakout/knowledge.py, rule for rule (the tests
  check that both advise identically). Coordinates are raw-frame pixels, velocities pixels
  per agent step; see envs_breakout/features.py.
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  import: [envs_breakout.features]
  define:
    # Where to put the paddle: under the predicted landing point while the ball falls,
    # under the ball while it rises (landing_x is None then).
    target_x: landing_x if landing_x is not None else ball_x
    # The paddle lags its controls by half a step: aim where it will stop (LEAD = 0.5).
    aim_x: paddle_center + 0.5 * (paddle_dx if paddle_dx is not None else 0)
    miss: target_x - aim_x

rules:
  # follow_ball — Listing 1: serve when there is no ball, else move toward the ball.
  - name: serve
    description: No ball on screen (before a serve, after a lost life) - throw one.
    when: ball_x is None
    prefer: FIRE
    tags: [paper, follow_ball]
  - name: chase_left
    when: ball_x is not None and ball_x < paddle_left
    prefer: LEFT
    tags: [paper, follow_ball]
  - name: chase_right
    when: ball_x is not None and ball_x > paddle_right
    prefer: RIGHT
    tags: [paper, follow_ball]

  # landing_point — move under the landing point, hold still inside a 9 px dead band
  # (each press moves the paddle ~22 px; a tighter band oscillates). Weight 2 outvotes
  # follow_ball where both speak.
  - name: land_serve
    when: ball_x is None
    prefer: FIRE
    weight: 2.0
    tags: [landing_point]
  - name: land_right
    when: ball_x is not None and miss > 9
    prefer: RIGHT
    weight: 2.0
    tags: [landing_point]
  - name: land_left
    when: ball_x is not None and miss < -9
    prefer: LEFT
    weight: 2.0
    tags: [landing_point]
  - name: land_hold
    when: ball_x is not None and abs(miss) <= 9
    prefer: NOOP
    weight: 2.0
    tags: [landing_point]

  # wall — the paper's future work: no LEFT at the left wall, no RIGHT at the right wall
  # (columns 8 and 151 are the play field's edges).
  - name: wall_left
    when: paddle_left <= 8
    forbid: [LEFT]
    tags: [paper, wall]
  - name: wall_right
    when: paddle_right >= 151
    forbid: [RIGHT]
    tags: [paper, wall]
