# @package mi
# The MI estimate of the STGCNN-MI kernels (paper eq. 1-2): one group, composed by the `mi`
# stage that precomputes the adjacency and by `warn` / `simulate`, whose online Warner must
# estimate it the same way. A data set's config may set the window (conf/data/*.yaml `mi:`).
window: 30                 # look-back samples per MI estimate (may reach before the observation window)
estimator: ksg             # ksg (Kraskov k-NN, nats) | histogram
k: 3                       # KSG neighbours
bins: 5                    # histogram bins per axis
min_samples: 10            # fewer valid samples -> weight 0
batch: 256                 # (step, pair) entries per batch of the numpy path (256 fits the CPU cache)
backend: numba             # numba (compiled) | numpy (the test oracle); results do not depend on it
