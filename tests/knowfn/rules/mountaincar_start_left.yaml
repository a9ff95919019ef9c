# MountainCar-v0 as a user wrote it in issue 16: obs = [position, velocity], actions 0 = push
# left, 1 = no push, 2 = push right. The energy-pumping rules (push the way the car moves)
# reach the flag; `start_left` ("while the car is nearly still, as at the start, push left
# first for a run-up", trusted twice as much) also fires at the slow top of every early swing
# to the right and pushes it back, so the tutor needs more steps: leaving it out raises the
# return (`knowfn play --ablate` finds it).
knowfn: 1
name: mountaincar-start-left
actions: [left, none, right]
features:
  define:
    position: obs[0]
    velocity: obs[1]
rules:
  - name: push_right
    description: Moving right - push right, add energy.
    when: velocity > 0
    prefer: right
  - name: push_left
    description: Moving left or standing still - push left, up the near slope.
    when: velocity <= 0
    prefer: left
  - name: start_left
    description: Nearly still (the start) - push left first, for a run-up.
    when: abs(velocity) < 0.01
    prefer: left
    weight: 2.0
