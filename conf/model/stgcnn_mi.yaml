# STGCNN-MI: the mutual-information (eq. 1-2) kernel
defaults:
  - base
  - _self_
name: stgcnn_mi
kernel: mi
