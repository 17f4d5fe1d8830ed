"""``python -m lcew.table3``: Table 3 (throughput, paired improvements of LCEW with 95 %
intervals), DRAC tail shares and Figs. 14-15 over the closed-loop cells."""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from lcew import stages


def run(cfg: DictConfig) -> dict:
    import mlflow

    from lcew.io import atomic_dir, write_json
    from lcew.simulation.table3 import distribution_figure, load_cells, safety_table, table3
    from lcew.tracking import stage_run

    cells, vehicles = load_cells(Path(cfg.simulations_dir))
    t3, safety = table3(cells), safety_table(cells, vehicles)
    with stage_run(cfg.tracking.store_dir, stages.experiment_name(cfg, "table3"), stage="table3",
                   params=stages.resolved(cfg), run_name="table3"):
        with atomic_dir(Path(cfg.out_dir)) as tmp:
            t3.to_csv(tmp / "table3.csv", index=False)
            safety.to_csv(tmp / "safety.csv", index=False)
            (tmp / "table3.md").write_text("## Table 3 (throughput, paired differences over seeds)\n\n"
                                           + t3.to_markdown(index=False) + "\n\n## Safety per method\n\n"
                                           + safety.to_markdown(index=False) + "\n")
            distribution_figure(vehicles).savefig(tmp / "distributions.png", dpi=120)
        flat = {f"p{r['penetration']}/{k}": float(v) for r in t3.to_dict("records")
                for k, v in r.items() if k != "penetration"}
        flat.update({f"{r['warning']}/{k}": float(v) for r in safety.to_dict("records")
                     for k, v in r.items() if k != "warning"})
        write_json(cfg.metrics_file, flat)
        mlflow.log_table(t3, artifact_file="table3.json")
        mlflow.log_table(safety, artifact_file="safety.json")
        mlflow.log_artifacts(cfg.out_dir)
    return flat


@hydra.main(version_base=stages.HYDRA_VERSION, config_path=stages.CONF_DIR, config_name="table3")
def main(cfg: DictConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
