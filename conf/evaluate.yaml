# Stage `evaluate`: Table 2 over every trained cell + constant-velocity / -acceleration rows.
defaults:
  - common
  - paths: default
  - data: sumo_merge
  - warning: lcew
  - _self_

batch_size: 32                # inference batches (speed only: results do not depend on it)
figures:
  model: stgcnn_mi           # Fig. 8a/9a-style predictions of this model (shortest horizon)
  samples: 2

warnings:                    # offline warnings on the test split (conflict onsets, predicted vs true)
  # the definition is conf/warning/ (warning.horizon: models trained at it are compared)
  match_tolerance_frames: 10 # a predicted onset matches a true one of the same pair within this
  pr_thw_buffers: [0.0, 0.3, 0.6]          # precision-recall points of the predictors
  pr_ttc_thresholds: [1.0, 2.0, 3.0, 4.0, 5.0]   # ... and of the TTC warner
  horizons: [20, 30, 40]     # the table also at these F (where models were trained), beside warning.horizon
  bootstrap: 500             # LC-event resamples of the intervals and the paired comparisons
  seed: 0                    # of the resamples and of the random warner (at registry.model's warning rate)

registry:                    # trained predictors as MLflow models (of their training runs)
  enabled: true
  model: stgcnn_mi           # ... this one at warning.horizon registered as name@alias, which
  name: lcew-stgcnn-mi       # simulate / warn load with checkpoint=models:/lcew-stgcnn-mi@warning
  alias: warning

models_dir: ${paths.models}
extracted_dir: ${paths.extracted}
adjacency_file: ${paths.adjacency}
out_dir: reports/${data.name}/table2
summary_file: metrics/${data.name}/table2.json
warnings_file: metrics/${data.name}/warnings.json        # the warning table, flat
warning_curves_file: metrics/${data.name}/warning_pr.csv # its precision-recall points (dvc plots)
metrics_file: metrics/${data.name}/evaluate.json  # the headline numbers (dvc metrics)

hydra:
  help:                      # `lcew-evaluate --help`
    header: |-
      lcew-evaluate: Table 2 (ADE, FDE, RMSE per model and horizon, constant-velocity / -acceleration rows, paired verdicts) and the offline warning table.
      Reads: models/, data/extracted/<data>/, data/adjacency/<data>/adjacency.pt
      Writes: reports/<data>/table2/, metrics/<data>/evaluate.json, table2.json, warnings.json, warning_pr.csv, MLflow run and registered predictor
