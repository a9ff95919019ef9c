# CartPole-v1 with the three kinds of rule a user writes (issue 16's acceptance case), for the
# ablation and report ranking tests: obs = [cart x, cart velocity, pole angle, pole angular
# velocity], actions 0 = push left, 1 = push right.
# - good: push the cart under the falling pole (angle + 0.5 * angular velocity says which way
#   it falls);
# - wrong, and trusted more a priori (weight 3 outvotes the good rules where it speaks): "brake"
#   a pole that swings right fast by pushing left, which makes it fall;
# - useless: a rule for a tiny region (the pole upright and still), where either push is fine;
#   it abstains in nearly every state.
knowfn: 1
name: cartpole-mixed
actions: [left, right]
features:
  define:
    angle: obs[2]
    angular_velocity: obs[3]
    falling: angle + 0.5 * angular_velocity
rules:
  - name: good_right
    description: The pole falls to the right - push right, under it.
    when: falling > 0
    prefer: right
  - name: good_left
    description: The pole falls to the left (or stands) - push left, under it.
    when: falling <= 0
    prefer: left
  - name: wrong_push
    description: The pole swings right fast - push left to brake it (wrong - it falls faster).
    when: angular_velocity > 0.3
    prefer: left
    weight: 3.0
  - name: useless_edge
    description: The pole balances on its knife edge (upright and still) - push right.
    when: abs(angle) < 0.001 and abs(angular_velocity) < 0.01
    prefer: right
