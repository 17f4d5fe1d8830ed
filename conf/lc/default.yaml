# Complete LC processes (paper §3.1): the one LC definition (extract, and calibrate's trials).
persist_s: 1.0             # the new lane must be held this long after the crossing
v_lat_threshold: 0.2       # m/s: |lateral velocity| below this = no lateral motion
max_lookback_s: 5.0        # search window for the start before the crossing
max_lookahead_s: 8.0       # ... and for the end after it (congested LCs settle slowly)
centre_tol_m: 0.8          # end: within this of the new lane's centre
kinds: [mainline, ramp]    # mainline (discretionary LCs) and/or ramp (merges): with the merge the
                           # active bottleneck most LCs are merges (issue 25)
crossing_s_range: auto     # auto: the merge area found in the map; null: anywhere; [lo, hi]
v_lat_smoothing_frames: 1  # centred moving average of v_d (1 = none)
complete_only: true
