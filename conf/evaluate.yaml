# Stage `evaluate`: Table 2 over every trained cell + constant-velocity / -acceleration rows.
defaults:
  - common
  - data: sumo_merge
  - _self_

batch_size: 32
figures:
  model: stgcnn_mi           # Fig. 8a/9a-style predictions of this model (shortest horizon)
  samples: 2

warnings:                    # offline warnings on the test split (OBB on predicted vs true futures)
  horizon: 20                # the warning horizon (2 s, paper §4): models trained at it are compared
  kind: lcew
  thw_buffer_s: 0.6          # eq. 5
  ttc_threshold_s: 3.0       # the TTC warner
  v_lat_threshold: 0.2
  metrics_file: metrics/${data.name}/warnings.json

models_dir: models
extracted_dir: data/extracted/${data.name}
adjacency_file: data/adjacency/${data.name}/adjacency.pt
out_dir: reports/${data.name}/table2
metrics_file: metrics/${data.name}/table2.json
