# Stage `train`: one model x horizon x seed cell (DVC matrix; Hydra multirun:
#   lcew-train --multirun model=stgcnn,stgcnn_l,stgcnn_mi horizon=15,20,30,40).
defaults:
  - common
  - paths: default
  - data: sumo_merge
  - model: stgcnn_mi
  - _self_

horizon: 20                  # prediction horizon F in frames (10 Hz)
seed: 0
batch_size: 16
trainer:
  max_epochs: 100            # paper §3.3
  accelerator: cpu
  deterministic: true
  log_every_n_steps: 5
  gradient_clip_val: 10.0    # plain SGD on metre-scale MSE diverges on fast traffic without it
threads: 0                   # torch threads per job (0: all cores); parallel multirun jobs: threads=1
resume: true                 # continue from the cell's last checkpoint if its config is unchanged
progress: true

extracted_dir: ${paths.extracted}
adjacency_file: ${paths.adjacency}
out_dir: ${paths.models}/${model.name}/h${horizon}/seed${seed}

hydra:
  help:                      # `lcew-train --help`
    header: |-
      lcew-train: one STGCNN / STGCNN-L / STGCNN-MI cell (model x horizon x seed); --multirun for the grid. An interrupted cell resumes exactly.
      Reads: data/extracted/<data>/, data/adjacency/<data>/adjacency.pt
      Writes: models/<model>/h<horizon>/seed<seed>/ (best.ckpt, last checkpoint, train_summary.json), one MLflow run per cell
