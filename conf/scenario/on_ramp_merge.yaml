# The on-ramp merge of docs/decisions.md "SUMO", modelled on INTERACTION's DR_CHN_Merging_ZS.
# Mainline along +x with its median border on y = 0; the analysis segment is x in [0, segment_length].
name: sumo_merge
lane_width: 3.5
upstream_length: 200.0       # mainline lead-in before the segment (not recorded)
mainline_lanes: 2
ramp_lanes: 2
downstream_lanes: 2
merge_start: 160.0           # the ramp joins here: 4-lane merge area
merge_end: 300.0             # the outer ramp lane ends here (mandatory merge)
segment_length: 440.0
ramp_length: 260.0
ramp_offset: 45.0            # lateral distance of the ramp's start from the mainline
exit_length: 100.0
mainline_speed: 22.22        # m/s (80 km/h)
ramp_speed: 16.67
bottleneck:                  # the edge past the segment; at mainline speed it is inert: the merge
  length: 300.0              # (4 -> 2 lanes, every ramp car merges) is the active bottleneck, its
  speed: 22.22               # queue upstream of merge_end (docs/decisions.md, "Bottleneck"); a
  lanes: 2                   # lower speed puts a downstream bottleneck back (the old 5.0 m/s, 3 lanes)
demand:
  # near the merge's capacity (recording: ~2160 veh/h out): the queue stands upstream of the
  # lane end and moves (minute speeds 0.1-16 m/s), and in the closed loop 1-6 % of the mainline
  # demand is still waiting at the entry at the end; the earlier 2600 overloaded the entry
  # (half of it never entered: docs/decisions.md, "Demand")
  mainline_veh_h: 1200.0
  ramp_veh_h: 900.0
  arrivals: poisson          # poisson | uniform
  # the composition (simulate sets lc_share to the penetration, closed_loop.penetration_as):
  # null: free -- every driver changes lanes at will (the recording); a share p: LC vehicles are
  # ramp merges and mainline drivers asked to change lanes once, at a point drawn in lc_window_m;
  # every other mainline driver keeps its lane (src/lcew/simulation/lc_demand.py)
  lc_share: null
  # null: the ramp at its demand in every row and mainline LC vehicles p of all vehicles, of the
  # LC vehicles a share p / (their share) equipped -- the paper's equipped LC vehicles / all = p,
  # LC demand rising with p; a fraction: the same total veh/h with an LC share p, this fraction
  # of it ramp merges, all equipped (the earlier default 0.8, the recording's mix: at 5 % the
  # ramp then carried 140 veh/h; docs/decisions.md "The penetration rows' composition")
  lc_ramp_fraction: null
  lc_window_m: [20.0, 280.0] # x of the request: on the segment, ending before the lane drop
  lc_request_s: 30.0         # s the request stands (SL2015 changes when its gap acceptance allows)
drivers:
  car_following: W99
  lane_changing: SL2015
  length: 4.6
  width: 1.8
  min_gap: 1.5               # W99 cc0
  accel: 2.6
  decel: 4.5
  emergency_decel: 9.0
  max_speed: 33.0
  speed_factor: normc(1,0.1,0.2,2)
  headway_unwarned: 1.7      # W99 cc1 [s]: the desired time gap of every driver
  headway_warned: 1.3        # response=headway: a warned driver's cc1 instead
  # the paper's response time (§4): 1.7 s without a warning, 1.3 s with one. delay: a
  # perception-reaction time after each stimulus (src/lcew/simulation/reaction_time.py);
  # headway: the earlier reading as W99 cc1 above (a capacity knob, kept to compare with)
  response: delay
  reaction_time_unwarned: 1.7
  reaction_time_warned: 1.3
  reaction_stimulus_decel: 0.5   # m/s^2: the leader braking harder than this is a stimulus
  reaction_look_ahead_m: 100.0   # a leader farther away is none
  reaction_release_ttc_s: 1.0    # a looming collision (TTC below this, or the gap below min_gap) is seen at once
  # gap acceptance with error: each driver's SL2015 lcAssertive (the gaps it requires are
  # divided by it) drawn lognormal: median 1 (SUMO's default), log-sd 0.3 -- 90 % of drivers in
  # [0.61, 1.64], some accepting too small gaps, some waiting for too large ones
  lc_assertive_median: 1.0
  lc_assertive_log_sd: 0.3
  vtype_attributes:          # further vType attributes, verbatim (e.g. cc2, lcSpeedGain)
    lcLaneDiscipline: 1.0    # SL2015 otherwise parks many cars astride a lane line in congestion,
                             # and their lane changes never settle in the new lane
    lcTimeToImpatience: 30.0 # s blocked until a driver's impatience reaches 1 (lcAssertive x 1.5);
                             # SUMO's default: never (read from SUMO 1.28; lcImpatience starts at 0)
