# A rule file "from the internet", for docs/security.md: it imports a Python module.
knowfn: 1
name: downloaded
features:
  import: [helpers]
actions: [left, right]
rules:
  - name: lean
    when: obs[2] > 0
    prefer: right
