"""The pipeline's stages, one module per stage (record, extract, mi, calibrate, train, evaluate,
simulate, table3, report; tune and warn beside them): each wires its Hydra config to library
calls of the domain packages, writes its outputs and logs one MLflow run. What the stages share
(the command wrapper, tracking, the model registry, code identity, headline numbers) lives here
too; the domain packages import none of it."""
