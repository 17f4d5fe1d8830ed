# Stage `mi`: adjacency sequences of every sample for every kernel (paper eq. 1-2, 6, 7).
defaults:
  - common
  - paths: default
  - mi_settings: default     # the MI estimate (conf/mi_settings/), shared with warn and simulate
  - _self_                   # before data: a data set's config may set its MI window
  - data: sumo_merge

# what the train grid needs: mi (STGCNN-MI: MI on positions, the paper), l2 (STGCNN), l (STGCNN-L);
# mi_displacement (MI on per-step displacements) for the signal ablation (model=stgcnn_mi_disp).
# dvc repro takes the list from params.yaml (grids.kernels).
kernels: [mi, l2, l]
n_jobs: -1                   # processes over LC events (-1: all cores); results do not depend on it
progress: true
figures:
  samples: 2                 # heatmaps of A_MI / A_L2 / A_L side by side (MLflow)
  seed: 0

extracted_dir: ${paths.extracted}
out_file: ${paths.adjacency}
summary_file: metrics/${data.name}/mi_summary.json

hydra:
  help:                      # `lcew-mi --help`
    header: |-
      lcew-mi: the interaction kernels of every sample: MI adjacency (KSG on positions / displacements) per observed step; L2 and L are recomputed at load.
      Reads: data/extracted/<data>/
      Writes: data/adjacency/<data>/adjacency.pt (with the MI settings), metrics/<data>/mi_summary.json, one MLflow run
