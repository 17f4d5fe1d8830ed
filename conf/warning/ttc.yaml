defaults:
  - base

kind: ttc
