# STGCNN-MI on displacements: the MI kernel computed on per-step displacements instead of
# positions (the signal ablation of docs/method.md; needs kernels=[..., mi_displacement] in the mi stage)
defaults:
  - base
  - _self_
name: stgcnn_mi_disp
kernel: mi_displacement
