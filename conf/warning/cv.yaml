# The conflict rule of lcew on constant-velocity predictions (Table 3's arm that asks whether
# the learned predictor adds anything in the closed loop).
defaults:
  - base

kind: cv
