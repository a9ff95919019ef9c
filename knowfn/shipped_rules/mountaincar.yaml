# MountainCar-v0 (Gymnasium classic control): obs = [position, velocity], actions 0 = push
# left, 1 = no push, 2 = push right. The energy-pumping heuristic: always push in the
# direction the car already moves, so every swing grows until the car reaches the flag
# (85 to 180 steps a game from the standing start, a return of -85 to -180; the
# time limit is 200 steps, -200). Used by bench/handover_dip.py (issue 15's handover dip).
knowfn: 1
name: mountaincar-velocity
actions: [left, none, right]
features:
  define:
    velocity: obs[1]
rules:
  - name: push_right
    description: Moving right (or about to) - push right, add energy.
    when: velocity > 0
    prefer: right
  - name: push_left
    description: Moving left or standing still (the start) - push left, up the near slope.
    when: velocity <= 0
    prefer: left
