# The embedded default: the `record` stage's SUMO recording (INTERACTION schema + lanelet2 map).
name: sumo_merge
path: data/raw/sumo_merge
map_file: null               # null: the one .osm / .osm_xy in `path`
tracks_glob: null            # null: every .csv / .parquet in `path`
agent_types: [car]
reference_lanelets: null     # null: the mainline's left border is found in the map
