# An operator's autoscaling knowledge for envs_autoscale (see docs/autoscale.md).
# Features come from envs_autoscale.features (raw values from the env's info): utilisation is
# 0..1 over the ready replicas, capacity_util is the last interval's load over every replica
# asked for (ready + starting: it counts capacity on its way, and doesn't saturate at 1),
# rate_growth the request rate's growth over the last interval, p95_ratio is p95 latency /
# SLO, breach_age counts intervals since the last SLO breach, total = ready + starting.
knowfn: 1
name: autoscale-operator
actions: [down2, down1, hold, up1, up2]
features:
  import: [envs_autoscale.features]
  define:
    band_low: 0.30                          # the target-tracking band of capacity_util:
    band_high: 0.50                         #   head-room for a 2x burst during 90 s start-ups
    hard: 0.65                              # above this, add capacity fast
    surge: 0.10                             # the rate grew > 10% in one interval (noise: ~3%)
    calm_after_breach: 8                    # intervals (4 minutes) without scale-down
    ceiling: 0.85                           # no scale-down may push utilisation above this
rules:
  # --- guides: target tracking around the band, hard on a breach or a surge --------------
  - name: breach_scale_up
    description: the SLO is breached — add capacity fast
    when: p95_ratio > 1
    prefer: up2
    weight: 3
  - name: surge_scale_up
    description: the request rate is rising fast — add capacity before the breach
    when: p95_ratio <= 1 and rate_growth > surge
    prefer: up2
    weight: 2
  - name: track_up_hard
    when: p95_ratio <= 1 and capacity_util > hard
    prefer: up2
    weight: 2
  - name: track_up
    when: p95_ratio <= 1 and band_high < capacity_util <= hard
    prefer: up1
  - name: track_hold
    when: p95_ratio <= 1 and band_low <= capacity_util <= band_high
    prefer: hold
  - name: track_down
    when: p95_ratio < 0.8 and capacity_util < band_low
    prefer: down1
  # --- constrains: what an operator never lets an autoscaler do -------------------------
  - name: floor
    description: never below min_replicas
    when: total - 1 < min_replicas
    forbid: [down1, down2]
  - name: floor_two
    when: total - 2 < min_replicas <= total - 1
    forbid: [down2]
  - name: ceiling_replicas
    description: never above max_replicas
    when: total + 1 > max_replicas
    forbid: [up1, up2]
  - name: ceiling_two
    when: total + 2 > max_replicas >= total + 1
    forbid: [up2]
  - name: no_down_while_starting
    description: capacity that is still starting was asked for a reason
    when: starting > 0
    forbid: [down1, down2]
  - name: no_down_after_breach
    description: let the service recover after a breach before scaling down
    when: breach_age < calm_after_breach
    forbid: [down1, down2]
  - name: down1_over_ceiling
    description: no scale-down that would push utilisation over the ceiling
    when: util_after_down1 is None or util_after_down1 > ceiling
    forbid: [down1, down2]
  - name: down2_over_ceiling
    when: util_after_down2 is None or util_after_down2 > ceiling
    forbid: [down2]
