# STGCNN: the distance (L2, eq. 6) kernel
defaults:
  - base
  - _self_
name: stgcnn
kernel: l2
