# The one warning definition shared by `evaluate`, `warn` and `simulate` (docs/method.md, "Conflicts
# and warnings"): pick a warner with warning=none|ttc|lcew|placebo|cv, override any value below.
kind: lcew                   # none | ttc | lcew | placebo | cv
horizon: 20                  # frames predicted and checked for conflicts (2 s, paper §4)
thw_buffer_s: 0.6            # eq. 5: rear box lengthened by current speed x this
buffer_scope: lateral        # lateral: only pairs in different lanes / changing lane; all: every pair (literal reading)
lateral_move_m: 1.0          # moving this far sideways within the horizon counts as changing lane
ongoing_lookback_s: 0.5      # a conflict at t0 or in this observed look-back is ongoing, not an onset
heading_chord_frames: 5      # a box's heading along a path: the chord from this many frames earlier ...
heading_min_step_m: 0.5      # ... kept while the chord is shorter (position noise would turn slow boxes)
ttc_threshold_s: 3.0         # the TTC warner
v_lat_threshold: 0.2         # the TTC warner: lateral speed that names the target lane
placebo_rate: 0.0            # placebo: warnings per ego-step (simulate sets LCEW's measured rate)
placebo_front_share: 0.5     # placebo: share of front warnings (simulate sets LCEW's)
placebo_seed: 0
