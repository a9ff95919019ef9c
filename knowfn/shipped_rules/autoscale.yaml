# An operator's autoscaling knowledge for envs_autoscale (see docs/autoscale.md).
# Features come from envs_autoscale.features (raw values from the env's info): utilisation is
# 0..1 over the ready replicas, p95_ratio is p95 latency / SLO, breach_age counts intervals
# since the last SLO breach, total = ready + starting replicas.
knowfn: 1
name: autoscale-operator
actions: [down2, down1, hold, up1, up2]
features:
  import: [envs_autoscale.features]
  define:
    band_low: 0.45                          # the target-tracking band of utilisation
    band_high: 0.75
    ceiling: 0.85                           # no scale-down may push utilisation above this
rules:
  # --- guides: target tracking around the band, and hard on a breach -------------------
  - name: breach_scale_up
    description: the SLO is breached — add capacity fast
    when: p95_ratio > 1
    prefer: up2
    weight: 3
  - name: track_up_hard
    when: p95_ratio <= 1 and utilisation > 0.9
    prefer: up2
    weight: 2
  - name: track_up
    when: p95_ratio <= 1 and band_high < utilisation <= 0.9
    prefer: up1
  - name: track_hold
    when: p95_ratio <= 1 and band_low <= utilisation <= band_high
    prefer: hold
  - name: track_down
    when: p95_ratio < 0.8 and utilisation < band_low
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
    description: let the service recover for 4 intervals (2 minutes) after a breach
    when: breach_age < 4
    forbid: [down1, down2]
  - name: down1_over_ceiling
    description: no scale-down that would push utilisation over the ceiling
    when: util_after_down1 is None or util_after_down1 > ceiling
    forbid: [down1, down2]
  - name: down2_over_ceiling
    when: util_after_down2 is None or util_after_down2 > ceiling
    forbid: [down2]
