# STGCNN-L: the longitudinal-gap (eq. 7) kernel
defaults:
  - base
  - _self_
name: stgcnn_l
kernel: l
