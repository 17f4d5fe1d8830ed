defaults:
  - base

kind: lcew
