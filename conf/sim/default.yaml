# How one SUMO run is stepped (record and simulate share it).
seed: 12345                  # the recording's seed; simulate's evaluation seeds come from params.yaml
step_length: 0.1             # s; 10 Hz like the INTERACTION data
lateral_resolution: 0.8      # m; SL2015 sublane resolution
warmup_min: 5.0
# s a vehicle stands before SUMO teleports it (SUMO's default: 300). SL2015 deadlocks at the
# merge's lane end (a merging car and the mainline car that stopped to let it in wait for each
# other; SUMO issues #4737, #5124) stood until the teleport in 6 of 16 no-warning cells at 15-25 %
# and held the lane for 5 min; queue waits without one stood at most 108 s. At 120 s those
# cells' throughput came back into the others' range (docs/decisions.md, "Deadlocks")
time_to_teleport: 120.0
collision_mingap_factor: 0.0 # 0: only physical overlap is a collision
penetration: 0.0             # share of vehicles carrying the warner
