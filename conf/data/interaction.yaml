# Real INTERACTION data (licensed per user, never committed):
#   lcew-extract data=interaction data.path=DIR data.map_file=MAP.osm
# DIR holds recorded trackfiles (vehicle_tracks_NNN.csv) or competition files (leading case_id).
name: interaction
path: null                   # required by extract: data.path=DIR on the command line
map_file: null               # e.g. .../maps/DR_CHN_Merging_ZS.osm (or .osm_xy); null: the one in `path`
tracks_glob: null            # e.g. "vehicle_tracks_00*.csv"
agent_types: [car]
reference_lanelets: null     # lanelet ids of the mainline's left border; null: the carriageway most tracks drive along
map_origin: [0.0, 0.0]       # lat, lon: lanelet2's UtmProjector origin for .osm maps (INTERACTION's is 0, 0)
max_distance_m: 2.0          # rows farther from every lanelet are off the map (excluded; most off -> error)
