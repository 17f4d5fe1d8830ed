# The embedded default: the `record` stage's SUMO recording (INTERACTION schema + lanelet2 map).
name: sumo_merge
path: data/raw/sumo_merge
map_file: null               # null: the one .osm / .osm_xy in `path`
tracks_glob: null            # null: every .csv / .parquet in `path`
agent_types: [car]
reference_lanelets: null     # null: the left border of the carriageway most tracks drive along
map_origin: [0.0, 0.0]       # lat, lon: lanelet2's UtmProjector origin (the recorder writes the map at it)
max_distance_m: 2.0          # rows farther from every lanelet are off the map (excluded; most off -> error)
