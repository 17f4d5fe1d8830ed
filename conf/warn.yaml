# Offline warnings over a recording with the online Warner (python -m lcew.warn warning.kind=ttc).
defaults:
  - common
  - data: sumo_merge
  - warning: lcew
  - roi: default
  - _self_

checkpoint: models/stgcnn_mi/h${warning.horizon}/seed0/best.ckpt   # the lcew predictor (its kernel and horizon)
mi_config_file: conf/mi.yaml # the MI settings the predictor's adjacency was built with
max_events: null             # only the first N LC events (a quick look)
progress: true
extracted_dir: data/extracted/${data.name}
out_file: reports/${data.name}/warnings_${warning.kind}.parquet
