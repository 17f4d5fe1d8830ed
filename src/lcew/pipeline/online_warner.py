"""The online :class:`~lcew.risk.warner.Warner` a command's resolved config asks for (warn and
simulate build it the same way)."""

from __future__ import annotations

from typing import Mapping

from lcew.config import from_mapping
from lcew.data.roi import RoiConfig
from lcew.errors import ConfigError, require_upstream
from lcew.kernels.adjacency import MI_KERNELS, MiConfig, check_mi_settings, mi_settings
from lcew.risk.warner import Warner, WarnerConfig
from lcew.risk.warnings import WarningConfig


def warner_from_config(plain: Mapping, *, obs_frames: int, store_dir, profile: bool = False) -> Warner:
    """The online Warner a command's resolved config asks for: ``warning`` (conf/warning/: none
    | ttc | lcew | placebo | cv), ``roi`` (conf/roi/, the extraction's rule), ``mi`` (conf/mi_settings/,
    the estimate the mi stage precomputed with) and, for lcew, the predictor in ``checkpoint`` (a
    path or a ``models:/`` URI of the store; it gives the kernel, and its horizon must be
    ``warning.horizon``)."""

    warning = from_mapping(WarningConfig, plain["warning"], "warning")
    roi = from_mapping(RoiConfig, plain["roi"], "roi")
    mi_cfg = from_mapping(MiConfig, plain["mi"], "mi")
    predictor, kernel = None, "mi"
    if warning.kind == "lcew":
        # Lightning and MLflow's pyfunc take seconds to import: only an lcew warner loads them
        from lcew.models.predictor import TracedPredictor, load_predictor  # noqa: PLC0415 (import cost, above)
        from lcew.pipeline.registry import resolve_checkpoint  # noqa: PLC0415 (import cost, above)

        checkpoint = plain["checkpoint"]
        model = load_predictor(require_upstream(resolve_checkpoint(checkpoint, store_dir), "train"))
        kernel = model.hparams.kernel
        if kernel in MI_KERNELS:  # the online MI must be the one the model learnt on
            check_mi_settings(
                model.hparams.get("mi_settings"),
                mi_settings(mi_cfg),
                f"checkpoint {checkpoint}",
                "this command's mi settings (conf/mi_settings/, or the data set's mi:)",
            )
        if int(model.hparams.horizon) != warning.horizon:
            raise ConfigError(
                "warning.horizon",
                f"{warning.horizon} frames, but checkpoint {checkpoint} "
                f"predicts {int(model.hparams.horizon)}",
            )
        predictor = TracedPredictor(model, int(model.hparams.obs_frames))
    elif warning.kind == "cv":
        from lcew.models.baselines import constant_velocity  # noqa: PLC0415 (torch: the cv warner's alone)

        # the same conflict rule on constant-velocity predictions, which read no adjacency:
        # none is built (kernel None)
        kernel, horizon = None, warning.horizon
        predictor = lambda x, a, m: constant_velocity(x, horizon) * m[:, None, None, :]  # noqa: E731
    return Warner(
        WarnerConfig(
            obs_frames=obs_frames, horizon=warning.horizon, kernel=kernel, roi=roi, mi=mi_cfg, warning=warning
        ),
        predictor,
        profile=profile,
    )
