# Shared hyper-parameters of STGCNN, STGCNN-L and STGCNN-MI (paper §2.1, §3.3):
# one backbone, the kernel picks the adjacency.
_target_: lcew.models.module.TrajectoryPredictor
hidden: 16                   # ST-GCNN channels
n_stgcnn: 1                  # ST-GCNN layers (Social-STGCNN default)
n_txpcnn: 5                  # TXP-CNN layers (Social-STGCNN default)
kernel_t: 3                  # temporal conv width
dropout: 0.0
lr: 0.01                     # paper §3.3 (the optimiser's; what tune sweeps)
optimizer:                   # any torch optimiser, built with the model's parameters
  _target_: torch.optim.SGD
  _partial_: true
  lr: ${..lr}
  momentum: 0.0
  weight_decay: 0.0
scheduler:                   # any torch LR scheduler, stepped once per epoch; null: none
  _target_: torch.optim.lr_scheduler.MultiStepLR
  _partial_: true
  milestones: [50]
  gamma: 0.2                 # 0.01 -> 0.002 after epoch 50 (paper §3.3)
inputs: both                 # position | displacement | both (relative to the last observed position)
position_scale: 1.0          # metres per network unit (conditioning only; metrics stay in metres)
