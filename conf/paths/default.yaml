# Where the stages put what the next ones read, each named once: a stage's own path keys
# (extracted_dir=..., adjacency_file=..., models_dir=...) default to these and may be set apart.
extracted: data/extracted/${data.name}               # extract's tables
adjacency: data/adjacency/${data.name}/adjacency.pt  # mi's kernels
models: models                                       # train's cells: <model>/h<horizon>/seed<seed>/
