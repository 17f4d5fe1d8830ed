# Real INTERACTION data (licensed per user, never committed):
#   python -m lcew.extract data=interaction data.path=DIR data.map_file=MAP.osm
# DIR holds recorded trackfiles (vehicle_tracks_NNN.csv) or competition files (leading case_id).
name: interaction
path: ???                    # required on the command line
map_file: null               # e.g. .../maps/DR_CHN_Merging_ZS.osm (or .osm_xy); null: the one in `path`
tracks_glob: null            # e.g. "vehicle_tracks_00*.csv"
agent_types: [car]
reference_lanelets: null     # lanelet ids of the mainline's left border, if the map has several roads
