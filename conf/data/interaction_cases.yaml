# @package _global_
# INTERACTION's competition format (licensed per user, never committed): files whose rows start
# with case_id, each case a scene of 4 s at 10 Hz (1 s observed + 3 s future):
#   lcew-extract data=interaction_cases data.path=DIR data.map_file=MAP.osm_xy
#   lcew-mi data=interaction_cases
# A case holds one sample per LC vehicle: its 10 observed and 30 future frames; the LC process
# need not be complete inside 4 s. Models used on it need T_obs = 10 and horizons <= 30.
data:
  name: interaction_cases
  path: null                 # required by extract: data.path=DIR, the folder of the case files
  map_file: null             # e.g. .../maps/DR_CHN_Merging_ZS.osm_xy (or .osm); null: the one in `path`
  tracks_glob: null          # e.g. "DR_CHN_Merging_ZS_val.csv"
  agent_types: [car]
  reference_lanelets: null   # null: the carriageway most tracks drive along
  map_origin: [0.0, 0.0]     # lat, lon of lanelet2's UtmProjector for .osm maps
  max_distance_m: 2.0
samples:
  obs_frames: 10             # the format's observed second
  future_frames: 30          # ... and its 3 s future
  stride: 1                  # every frame an anchor: the one whose window fits the case is kept
lc:
  complete_only: false       # a 4 s case rarely holds a whole LC process
mi:
  window: 10                 # the observed second is all there is to look back on
  min_samples: 5
