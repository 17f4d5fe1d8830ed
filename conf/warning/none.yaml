defaults:
  - base

kind: none
