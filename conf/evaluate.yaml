# Stage `evaluate`: Table 2 over every trained cell + constant-velocity / -acceleration rows.
defaults:
  - common
  - data: sumo_merge
  - _self_

batch_size: 32
figures:
  model: stgcnn_mi           # Fig. 8a/9a-style predictions of this model (shortest horizon)
  samples: 2

models_dir: models
extracted_dir: data/extracted/${data.name}
adjacency_file: data/adjacency/${data.name}/adjacency.pt
out_dir: reports/${data.name}/table2
metrics_file: metrics/${data.name}/table2.json
