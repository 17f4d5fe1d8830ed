"""Trajectory predictors: the Social-STGCNN backbone with a kernel choice, baselines, metrics."""
