"""``python -m lcew.table3``: Table 3 (throughput, paired improvements of LCEW with 95 %
intervals), DRAC tail shares and Figs. 14-15 over the closed-loop cells."""

from __future__ import annotations

import math
from pathlib import Path

import hydra
from omegaconf import DictConfig

from lcew import stages


def run(cfg: DictConfig) -> dict:
    import mlflow
    import pandas as pd

    from lcew.io import atomic_dir, write_json
    from lcew.simulation.table3 import (distribution_figures, load_cells, paired_safety,
                                        safety_table, ssm_section, table3)
    from lcew.tracking import stage_run

    cells, vehicles = load_cells(Path(cfg.simulations_dir))
    t3, safety = table3(cells), safety_table(cells, vehicles)
    paired = pd.concat([paired_safety(cells, c) for c in
                        ("max_drac_share_above_2_4", "max_drac_share_above_3", "collisions")],
                       ignore_index=True)
    ssm = ssm_section(Path(cfg.ssm_check_dir), cells)
    ssm_md = ("" if ssm is None else "\n\n## DRAC against SUMO's SSM device (one run)\n\n"
              + pd.DataFrame([ssm]).T.rename(columns={0: "value"}).to_markdown() + "\n")
    with stage_run(cfg.tracking.store_dir, stages.experiment_name(cfg, "table3"), stage="table3",
                   params=stages.resolved(cfg), run_name="table3"):
        with atomic_dir(Path(cfg.out_dir)) as tmp:
            t3.to_csv(tmp / "table3.csv", index=False)
            safety.to_csv(tmp / "safety.csv", index=False)
            paired.to_csv(tmp / "safety_paired.csv", index=False)
            (tmp / "table3.md").write_text(
                "## Table 3 (throughput, paired differences over seeds, 95 % t intervals)\n\n"
                + t3.to_markdown(index=False) + "\n\n## Safety per method (all cells)\n\n"
                + safety.to_markdown(index=False)
                + "\n\n## Safety, paired differences LCEW - other per cell\n\n"
                + paired.to_markdown(index=False) + "\n" + ssm_md)
            for name, fig in distribution_figures(vehicles).items():
                fig.savefig(tmp / name, dpi=120)
        flat = {f"p{r['penetration']}/{k}": float(v) for r in t3.to_dict("records")
                for k, v in r.items() if k != "penetration"}
        flat.update({f"{r['warning']}/{k}": float(v) for r in safety.to_dict("records")
                     for k, v in r.items() if k != "warning"})
        if ssm is not None:
            flat.update({f"ssm_check/{k}": float(v) for k, v in ssm.items()})
        # dvc metrics and MLflow take finite numbers (a missing pairing gives NaN)
        flat = {k: v for k, v in flat.items() if math.isfinite(v)}
        write_json(cfg.metrics_file, flat)
        mlflow.log_metrics(flat)
        mlflow.log_table(t3, artifact_file="table3.json")
        mlflow.log_table(safety, artifact_file="safety.json")
        mlflow.log_table(paired, artifact_file="safety_paired.json")
        mlflow.log_artifacts(cfg.out_dir)
    return flat


@hydra.main(version_base=stages.HYDRA_VERSION, config_path=stages.CONF_DIR, config_name="table3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
