# How one SUMO run is stepped (record and simulate share it).
seed: 12345                  # the recording's seed; simulate's evaluation seeds come from params.yaml
step_length: 0.1             # s; 10 Hz like the INTERACTION data
lateral_resolution: 0.8      # m; SL2015 sublane resolution
warmup_min: 5.0
time_to_teleport: 300.0
collision_mingap_factor: 0.0 # 0: only physical overlap is a collision
penetration: 0.0             # share of vehicles carrying the warner
