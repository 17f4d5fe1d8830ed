"""Every stage config composes with Hydra and builds the library's validated dataclasses: a
key renamed in a YAML file or a dataclass (drift between the two) fails here, not mid-run."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf

from lcew.config import from_mapping
from lcew.data.roi import RoiConfig
from lcew.kernels.adjacency import MiConfig
from lcew.pipeline.stages import resolved
from lcew.risk.warnings import WARNING_KINDS, WarningConfig
from lcew.simulation.closed_loop import ClosedLoopConfig
from lcew.simulation.config import ScenarioConfig, SimConfig

WARNING_STAGES = ("evaluate", "warn", "simulate")


def test_extract_and_record_sections_build(compose):
    from lcew.pipeline.extract import typed_configs as extract_typed
    from lcew.pipeline.record import typed_configs as record_typed

    data, lc, roi, samples = extract_typed(compose("extract", []))
    assert roi == from_mapping(RoiConfig, resolved(compose("warn", []))["roi"], "roi")
    assert samples.obs_frames > 0 and lc.persist_s > 0 and data.name
    scenario, sim, rec = record_typed(compose("record", []))
    assert scenario.segment_length > 0 and sim.step_length > 0 and rec is not None


def test_mi_section_builds(compose):
    from lcew.pipeline.mi import typed_configs

    mi_cfg, kernels = typed_configs(compose("mi", []))
    assert isinstance(mi_cfg, MiConfig) and set(kernels) == {"mi", "l2", "l"}


@pytest.mark.parametrize("stage", WARNING_STAGES)
@pytest.mark.parametrize("kind", WARNING_KINDS)
def test_one_warning_group_for_every_stage_that_warns(compose, stage, kind):
    plain = resolved(compose(stage, [f"warning={kind}"]))
    cfg = from_mapping(WarningConfig, plain["warning"], "warning")
    assert cfg.kind == kind
    # the same definition everywhere: only the kind differs between the group's files
    base = from_mapping(WarningConfig, resolved(compose("evaluate", []))["warning"], "warning")
    assert cfg.thw_buffer_s == base.thw_buffer_s and cfg.horizon == base.horizon


def test_simulate_sections_build(compose):
    plain = resolved(compose("simulate", []))
    from_mapping(ScenarioConfig, plain["scenario"], "scenario")
    from_mapping(SimConfig, plain["sim"], "sim")
    cl = from_mapping(ClosedLoopConfig, plain["closed_loop"], "closed_loop")
    assert cl.response_time_scope == "lc" and cl.ego_kinds == ("mainline",)
    assert from_mapping(RoiConfig, plain["roi"], "roi") == RoiConfig()


def test_a_misspelt_key_is_refused(compose):
    from lcew.errors import ConfigError

    plain = resolved(compose("simulate", ["+closed_loop.reponse_time_scope=trip"]))
    with pytest.raises(ConfigError, match="closed_loop.reponse_time_scope"):
        from_mapping(ClosedLoopConfig, plain["closed_loop"], "closed_loop")


def test_the_optimiser_and_scheduler_are_config(compose):
    """conf/model/base.yaml builds the paper's SGD (0.01, x0.2 after epoch 50); an override
    swaps the optimiser without code (as `tune` or a user would)."""
    import torch
    from hydra.utils import instantiate

    def module(overrides):
        cfg = compose("train", overrides)
        plain = {k: v for k, v in OmegaConf.to_container(cfg.model, resolve=True).items() if k != "name"}
        return instantiate(plain, obs_frames=20, horizon=cfg.horizon)

    conf = module(["model.lr=0.03"]).configure_optimizers()
    opt, sched = conf["optimizer"], conf["lr_scheduler"]["scheduler"]
    assert isinstance(opt, torch.optim.SGD) and opt.param_groups[0]["lr"] == 0.03
    assert isinstance(sched, torch.optim.lr_scheduler.MultiStepLR)
    assert dict(sched.milestones) == {50: 1} and sched.gamma == 0.2
    adam = module(
        ["model.optimizer._target_=torch.optim.Adam", "~model.optimizer.momentum", "model.scheduler=null"]
    ).configure_optimizers()
    assert isinstance(adam, torch.optim.Adam) and adam.param_groups[0]["lr"] == 0.01


def test_calibrate_and_data_set_sections_build(compose):
    """calibrate's search space and the case-set config (a global package) compose and build."""
    from lcew.pipeline.calibrate import typed_configs as calibrate_typed
    from lcew.pipeline.extract import typed_configs as extract_typed
    from lcew.pipeline.mi import typed_configs as mi_typed

    plain, cal, start, sim, roi = calibrate_typed(compose("calibrate", []))
    assert set(start) <= set(cal.space) and sim.seed != resolved(compose("record", []))["sim"]["seed"]
    data, lc, _, samples = extract_typed(compose("extract", ["data=interaction_cases", "data.path=x"]))
    assert (samples.obs_frames, samples.future_frames, lc.complete_only) == (10, 30, False)
    mi_cfg, _ = mi_typed(compose("mi", ["data=interaction_cases"]))
    assert mi_cfg.window == 10 and data.name == "interaction_cases"


@pytest.mark.parametrize("data", ["sumo_merge", "interaction_cases"])
def test_the_online_warner_estimates_mi_as_the_mi_stage_did(compose, data):
    """One MI group (conf/mi_settings/) in mi, warn and simulate: the Warner's MI settings are
    the precompute's, a data set's own MI window included (interaction_cases: 10 frames)."""
    from lcew.pipeline.mi import typed_configs as mi_typed

    precompute, _ = mi_typed(compose("mi", [f"data={data}"]))
    for stage in ("warn", "simulate"):
        online = from_mapping(MiConfig, resolved(compose(stage, [f"data={data}"]))["mi"], "mi")
        assert online == precompute, stage
    assert precompute.window == (10 if data == "interaction_cases" else 30)
