# LC region of interest (paper §3.2, Fig. 7): extract builds the ROIs with it, and the online
# Warner of `warn` and `simulate` uses the same rule.
front_thw_s: 5.0           # forward area: gap <= THW x ego speed
rear_range_m: 250.0        # rear area: sensor range
adjacent_lanes: 1          # the ego's lane and this many lanes on each side
ttc_threshold_s: 5.0       # Table 1: TTC below this is a hazardous event
chunk_events: 64
