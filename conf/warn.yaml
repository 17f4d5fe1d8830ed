# Offline warnings over a recording with the online Warner (lcew-warn warning.kind=ttc).
defaults:
  - common
  - paths: default
  - warning: lcew
  - roi: default
  - mi_settings: default     # the MI estimate the predictor's adjacency was built with
  - _self_
  - data: sumo_merge         # last: a data set's config may set its MI window

checkpoint: ${paths.models}/stgcnn_mi/h${warning.horizon}/seed0/best.ckpt   # the lcew predictor (its kernel and horizon)
max_events: null             # only the first N LC events (a quick look)
progress: true
extracted_dir: ${paths.extracted}
out_file: reports/${data.name}/warnings_${warning.kind}.parquet

hydra:
  help:                      # `lcew-warn --help`
    header: |-
      lcew-warn: the online Warner over a recording's LC processes, frame by frame (the object the closed loop uses).
      Reads: data/extracted/<data>/, the predictor (checkpoint=)
      Writes: reports/<data>/warnings_<kind>.parquet
