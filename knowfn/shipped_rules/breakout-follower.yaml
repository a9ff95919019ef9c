knowfn: 1
name: breakout-follower
description: >
  A deliberately imperfect tutor for Breakout (issue 15): only the paper's Listing 1 ball
  follower (serve, then move the paddle towards the ball's x) plus the wall constrain, without
  rules/breakout.yaml's landing-point guide. It chases where the ball is, not where it will
  land, so it misses fast balls: an agent that learns from it should end up better than it.
  Same features and coordinates as rules/breakout.yaml (raw-frame pixels, see
  envs_breakout/features.py).
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  import: [envs_breakout.features]

rules:
  # follow_ball - Listing 1: serve when there is no ball, else move toward the ball.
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

  # wall - no LEFT at the left wall, no RIGHT at the right wall (columns 8 and 151 are the
  # play field's edges).
  - name: wall_left
    when: paddle_left <= 8
    forbid: [LEFT]
    tags: [paper, wall]
  - name: wall_right
    when: paddle_right >= 151
    forbid: [RIGHT]
    tags: [paper, wall]
