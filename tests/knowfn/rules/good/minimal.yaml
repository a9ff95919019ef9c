knowfn: 1
actions: [A, B]
rules:
  - name: always_a
    prefer: A
