defaults:
  - base

kind: placebo
