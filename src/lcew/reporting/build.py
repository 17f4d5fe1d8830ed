"""The study on one self-contained HTML page: Tables 1-3, the warning evaluation, the safety
tables and the figures, rendered from the pipeline's DVC outputs (never from the network) with a
Jinja2 template; images are embedded as base64 PNG.

A section whose inputs are not there yet (a partial pipeline) says which stage makes them
instead of failing the page. Figures are drawn with the same functions the stages log to MLflow.
"""

from __future__ import annotations

import base64
import io
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from lcew.data.roi import RISK_CLASSES
from lcew.io import atomic_file
from lcew.kernels.precompute import heatmap_figure, load
from lcew.models.prediction_errors import MODEL_LABELS, prediction_figure
from lcew.models.predictor import find_cells
from lcew.risk.warning_scores import EGO_SUMMARY_COLUMNS, pr_figure, roc_figure
from lcew.simulation.comparison import ENDPOINT_COLUMNS, OUTCOME_MEANINGS
from lcew.simulation.reactions import lc_accelerations
from lcew.simulation.recorder import speed_density_figure

log = logging.getLogger(__name__)

TEMPLATE_DIR = Path(__file__).parent / "templates"


@dataclass(frozen=True)
class ReportInputs:
    """Where the report reads from (conf/report.yaml); all relative to the repository root."""

    data_name: str
    record_summary: Path
    record_per_minute: Path
    extract_summary: Path
    table1: Path
    table1_reach: Path
    extracted_dir: Path
    adjacency_file: Path
    mi_summary: Path
    models_dir: Path
    table2_dir: Path
    warnings_pr: Path
    table3_dir: Path
    ssm_check_dir: Path
    simulations_dir: Path
    calibrate_dir: Path | None = None
    lock_file: Path = Path("dvc.lock")  # not read: the page hashes its inputs themselves


@dataclass
class Section:
    id: str
    title: str
    blocks: list[dict] = field(default_factory=list)
    missing: str | None = None

    def text(self, text: str) -> None:
        self.blocks.append({"kind": "text", "text": text})

    def table(self, df: pd.DataFrame, caption: str, digits: int = 3) -> None:
        html = df.to_html(index=False, border=0, na_rep="–", float_format=lambda v: f"{v:.{digits}g}")
        self.blocks.append({"kind": "table", "html": html, "caption": caption})

    def figure(self, fig, caption: str) -> None:
        import matplotlib.pyplot as plt

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
        plt.close(fig)
        self.png(buf.getvalue(), caption)

    def png(self, data: bytes, caption: str) -> None:
        self.blocks.append({"kind": "figure", "png": base64.b64encode(data).decode(), "caption": caption})


def _section(sid: str, title: str, needs: list[tuple[Path, str]], fill: Callable[[Section], None]) -> Section:
    """A section filled by ``fill`` if every needed path exists, else one naming the stage."""
    s = Section(sid, title)
    absent = [(p, stage) for p, stage in needs if not Path(p).exists()]
    if absent:
        p, stage = absent[0]
        s.missing = f"{p} does not exist (run `dvc repro {stage}`)."
        return s
    fill(s)
    return s


def _json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


def recording_section(inp: ReportInputs) -> Section:
    def fill(s: Section) -> None:

        rec = _json(inp.record_summary)
        keys = [
            "duration_min",
            "vehicles",
            "mainline_vehicles",
            "ramp_vehicles",
            "lane_changes_mainline",
            "ramp_merges",
            "mean_speed_merge_area_mps",
            "mean_density_merge_area_veh_per_km",
            "collisions",
            "teleports",
            "emergency_brakes",
        ]
        s.table(
            pd.DataFrame([{"quantity": k, "value": rec[k]} for k in keys if k in rec]),
            "The default data: one SUMO recording of the on-ramp merge (after its warm-up).",
            4,
        )
        s.figure(
            speed_density_figure(pd.read_csv(inp.record_per_minute)),
            "Congestion in the merge area, one point per recorded minute: speed against "
            "density (left), and over time (right).",
        )

    return _section(
        "recording", "Recording", [(inp.record_summary, "record"), (inp.record_per_minute, "record")], fill
    )


def table1_section(inp: ReportInputs) -> Section:
    def fill(s: Section) -> None:
        t1 = pd.read_csv(inp.table1)
        s.table(
            t1,
            "Table 1: risk types of the ROI vehicles around each LC ego (direct: the "
            "target-lane neighbours; indirect forward / rear: further ahead / behind).",
        )
        ex = _json(inp.extract_summary)
        keys = [
            k
            for k in (
                "lc_events",
                "lc_events_left",
                "lc_events_right",
                "lc_duration_s_median",
                "roi_size_mean",
                "roi_front_mean",
                "roi_rear_mean",
                "lc_ego_speed_median_mps",
                "samples",
                "agents_per_sample_mean",
            )
            if k in ex
        ]
        s.table(
            pd.DataFrame([{"quantity": k, "value": ex[k]} for k in keys]),
            "LC events extracted from the tracks and the samples built from them.",
            4,
        )
        reach = pd.read_csv(inp.table1_reach)
        shares = {f"{c} %": 100 * reach[f"{c}_proportion"] for c in RISK_CLASSES}
        s.table(
            pd.DataFrame(
                {
                    "forward THW (s)": reach["front_thw_s"],
                    "rear range (m)": reach["rear_range_m"],
                    "Table 1's ROI": reach["configured"].map({True: "yes", False: ""}),
                    "ROI vehicles, mean": reach["roi_size_mean"],
                    "ahead, mean": reach["roi_front_mean"],
                    "behind, mean": reach["roi_rear_mean"],
                    "hazardous pairs": reach["hazardous"],
                    **shares,
                }
            ),
            "Table 1 at other ROI reaches, with the ROI's size per LC frame (ego included). The "
            "paper's shares are 56.2 / 36.7 / 7.1 % at 5 s ahead and 250 m behind, yet the ROIs "
            "it draws hold 7 and 9 vehicles (Fig. 8a, 9a): compare a split at a like ROI size. "
            "The rear share follows the rear range; the forward share, the traffic ahead.",
            3,
        )

    return _section(
        "table1",
        "Table 1 and the extracted LC events",
        [(inp.table1, "extract"), (inp.extract_summary, "extract"), (inp.table1_reach, "extract")],
        fill,
    )


def adjacency_section(inp: ReportInputs, n_samples: int, seed: int) -> Section:
    def fill(s: Section) -> None:

        mi = _json(inp.mi_summary)
        s.text(
            f"MI kernel over {mi.get('samples')} samples: mean {mi.get('mi_mean', float('nan')):.3f}, "
            f"non-zero share {mi.get('mi_nonzero_share', float('nan')):.2f}."
        )
        spread = [
            {"kernel": k, "within-sample cv (all samples)": mi[f"{k}_within_sample_cv_all"]}
            for k in ("mi", "mi_displacement", "l2", "l")
            if f"{k}_within_sample_cv_all" in mi
        ]
        if spread:
            s.table(
                pd.DataFrame(spread),
                "How much each kernel tells a sample's partners apart: the standard deviation of "
                "a_ij over the pairs of a sample at t0, over its mean, averaged over samples (near 0: "
                "every partner weighs the same).",
            )
        adj = load(inp.adjacency_file)  # the stored MI (L2 and L are closed-form)
        rng = np.random.default_rng(seed)
        n = len(adj.sample_id)
        pos = sorted(rng.choice(n, size=min(n_samples, n), replace=False).tolist())
        s.figure(
            heatmap_figure(adj, pos, [int(adj.sample_id[p]) for p in pos]),
            "Fig. 8b/9b style: the MI adjacency of chosen samples at the last observed step "
            "(vehicle by vehicle; brighter: more mutual information).",
        )

    return _section(
        "adjacency", "Adjacency kernels", [(inp.adjacency_file, "mi"), (inp.mi_summary, "mi")], fill
    )


def table2_section(inp: ReportInputs, figure_model: str, figure_samples: int) -> Section:
    def fill(s: Section) -> None:

        label = lambda m: MODEL_LABELS.get(m, m)  # noqa: E731  (the names of table2.md)
        t2 = pd.read_csv(inp.table2_dir / "table2.csv").assign(model=lambda t: t["model"].map(label))
        for vehicles, what in (("all", "all ROI vehicles"), ("ego", "the LC ego alone")):
            part = t2[t2["vehicles"] == vehicles]
            if part.empty:
                continue
            has_ci = part["ci95"].notna().any()
            cell = part.apply(
                lambda r, has_ci=has_ci: (
                    f"{r['mean']:.3f}" + (f" ± {r['ci95']:.3f}" if has_ci and pd.notna(r["ci95"]) else "")
                ),
                axis=1,
            )
            wide = (
                part.assign(cell=cell)
                .pivot_table(index=["metric", "horizon"], columns="model", values="cell", aggfunc="first")
                .reset_index()
            )
            wide.columns.name = None  # else a header cell "model" over an empty column
            seeds = int(part["seeds"].max())
            s.table(
                wide,
                f"Table 2, {what}: errors in metres on the test windows "
                f"({seeds} training seed{'s' if seeds > 1 else ''}"
                + ("; mean ± 95 % interval" if has_ci else "; no interval from one seed")
                + ").",
            )
        verdict_file = inp.table2_dir / "verdicts.csv"
        if verdict_file.exists():
            v = pd.read_csv(verdict_file)
            v = v[v["vehicles"] == "all"].drop(columns="vehicles")
            v = v.assign(**{c: v[c].map(label) for c in ("model", "reference") if c in v.columns})
            s.table(
                v.round({"difference": 3, "ci_low": 3, "ci_high": 3}),
                "The kernel claim, all ROI vehicles: paired differences model − reference in metres "
                "(seed by seed on the same test windows; negative: the model errs less), 95 % t "
                "interval over the training seeds; better / worse where the interval excludes 0, "
                "undecided otherwise (always with one seed).",
            )
        cells = find_cells(inp.models_dir)
        if figure_samples and figure_model in set(cells["model"]):
            h = int(cells[cells["model"] == figure_model]["horizon"].min())
            s.figure(
                prediction_figure(
                    cells, inp.extracted_dir, inp.adjacency_file, figure_model, h, figure_samples
                ),
                f"Fig. 8a/9a style: observed history, true and predicted futures of "
                f"{figure_model} at horizon {h} on test samples.",
            )

    return _section(
        "table2",
        "Table 2: trajectory prediction",
        [(inp.table2_dir / "table2.csv", "evaluate"), (inp.models_dir, "train")],
        fill,
    )


#: the columns of the report's pair-level warning table
WARNING_PAIR_COLUMNS = (
    "warner",
    "stratum",
    "n",
    "prevalence",
    "tp",
    "fp",
    "fn",
    "tn",
    "mcc",
    "precision",
    "recall",
    "f1",
)


def warnings_section(inp: ReportInputs) -> Section:
    def fill(s: Section) -> None:
        w = pd.read_csv(inp.table2_dir / "warnings.csv")
        if "horizon" not in w.columns:  # a table from before the horizons
            w = w.assign(horizon=0)
        ego_cols = [c for c in EGO_SUMMARY_COLUMNS if c in w.columns]
        for h, g in w[(w["level"] == "ego") & (w["stratum"] == "all")].groupby("horizon"):
            s.table(
                g.sort_values("mcc", ascending=False)[ego_cols] if "mcc" in g else g[ego_cols],
                f"Offline warnings on the test split at F = {h}, ego level (what the driver sees), "
                "sorted by the Matthews correlation with its 95 % interval over LC-event resamples; "
                "always, never and random (at STGCNN-MI's rate) warning are the rows any warner must "
                "beat. ROC / PR AUC rank each warner's score; lead times are of hits, against the "
                "paper's 1.3 / 1.7 s reaction times.",
            )
        comparisons = inp.table2_dir / "warnings_comparisons.csv"
        if comparisons.exists():
            s.table(
                pd.read_csv(comparisons),
                "Each warner minus the reference, paired on the same LC-event resamples: an "
                "interval that holds 0 does not tell the two apart.",
            )
        first = w["horizon"].min()
        graded = w[(w["level"] == "ego") & (w["horizon"] == first) & w["stratum"].str.contains(":")]
        if len(graded):
            cols = [c for c in ("warner", "stratum", "positives", "recall", "mcc", "roc_auc") if c in w]
            s.table(
                graded[graded["warner"].isin(("stgcnn_mi", "cv", "ttc", "always", "random"))][cols],
                f"Ego level at F = {first} by the truth's severity (the true future of the conflicting "
                "pair: severe = min TTC < 1.5 s or max DRAC > 3 m/s², moderate = min TTC < 3 s) and "
                "by the distance of its first conflict from the ego: that grade's conflicts against "
                "every sample without one; recall = the share of them warned.",
            )
        pair_cols = [c for c in WARNING_PAIR_COLUMNS if c in w.columns]
        s.table(
            w[(w["level"] == "pair") & (w["horizon"] == first)][pair_cols],
            f"Pair level at F = {first} (the onset of a conflict of one ROI pair), per Table 1 class.",
        )
        if inp.warnings_pr.exists():
            curves = pd.read_csv(inp.warnings_pr)
            if "horizon" in curves.columns:
                curves = curves[curves["horizon"] == curves["horizon"].min()]
            s.figure(
                pr_figure(curves),
                "Precision against recall (ego level): the predictors over THW_buffer, TTC over "
                "its threshold.",
            )
        per_sample = inp.table2_dir / "warnings_per_sample.csv"
        if per_sample.exists():
            egos = pd.read_csv(per_sample)
            if "score" in egos.columns:
                s.figure(
                    roc_figure(egos[egos["horizon"] == egos["horizon"].min()]),
                    "ROC of each warner's score (ego level): recall against the false-alarm rate.",
                )

    return _section("warnings", "Offline warnings", [(inp.table2_dir / "warnings.csv", "evaluate")], fill)


THROUGHPUT_COLUMNS = [
    "penetration",
    "seeds",
    "throughput_none",
    "throughput_placebo",
    "throughput_ttc",
    "throughput_lcew",
    "lcew_minus_none",
    "lcew_minus_none_ci95",
    "lcew_minus_ttc",
    "lcew_minus_ttc_ci95",
    "lcew_minus_placebo",
    "lcew_minus_placebo_ci95",
    "ttc_minus_placebo",
    "ttc_minus_placebo_ci95",
    "lcew_minus_none_mde",
]


def table3_section(inp: ReportInputs) -> Section:
    def fill(s: Section) -> None:
        t3 = pd.read_csv(inp.table3_dir / "table3.csv")
        meta = inp.table3_dir / "meta.json"
        period = (
            _json(meta).get("measured_period", "the measured period")
            if meta.exists()
            else "the measured period"
        )
        s.table(
            t3[[c for c in THROUGHPUT_COLUMNS if c in t3.columns]],
            f"Table 3: vehicles leaving the segment in {period}, per penetration; "
            "differences are means of per-seed paired differences with 95 % t intervals "
            "(_mde: the smallest difference these seeds would detect).",
        )
        endpoints_file = inp.table3_dir / "endpoints.csv"
        if endpoints_file.exists():
            endpoints = pd.read_csv(endpoints_file)
            keep = [c for c in ENDPOINT_COLUMNS if c in endpoints.columns and c != "population"]
            primary = endpoints.loc[endpoints["family"] == "primary", keep]
            names = "; ".join(
                f"`{o}`: {OUTCOME_MEANINGS[o]}" if o in OUTCOME_MEANINGS else f"`{o}`"
                for o in dict.fromkeys(primary["outcome"])
            )
            s.table(
                primary,
                "Primary endpoints, fixed in conf/table3.yaml before the run: per penetration "
                f"one safety and one efficiency endpoint ({names}) for LCEW − none; "
                "per-seed differences with "
                "95 % t intervals, seeds up / down with the sign test, the paired t test's p "
                "adjusted by Holm over the primary family, the minimum detectable difference, "
                "and the LC-event-level difference with a cluster-bootstrap interval (seeds "
                "resampled). 'cannot tell': adjusted p ≥ 0.05. claim: the paper's effect "
                "(conf/table3.yaml endpoints.claims) tested as the null against a smaller one, "
                "Holm over the primary family: 'ruled out' when these seeds reject it. "
                "Secondary comparisons: endpoints.csv.",
            )
        tail_file = inp.table3_dir / "tail.csv"
        if tail_file.exists():
            s.table(
                pd.read_csv(tail_file).drop(columns=["note"]),
                "DRAC tail by peaks over threshold: a generalised Pareto fit to the per-vehicle "
                "max DRAC (either role, primary population) above the threshold, per method and "
                "penetration; p_pot is the fitted probability of exceeding the level, with a 95 % "
                "interval from resampling seeds, beside the counted share (p_empirical). NaN: "
                "too few excesses to fit (tail.csv says how many).",
            )
            diff_file = inp.table3_dir / "tail_comparison.csv"
            if diff_file.exists() and len(diff := pd.read_csv(diff_file)):
                s.table(
                    diff,
                    "The primary comparison's difference of the fitted tail probabilities "
                    "(paired seeds resampled).",
                )
        outliers_file = inp.table3_dir / "outliers.csv"
        if outliers_file.exists():
            outliers = pd.read_csv(outliers_file)
            if len(outliers):
                s.table(outliers, "Outlier cells (teleports, collisions, gridlock): named, not dropped.")
        primary = pd.read_csv(inp.table3_dir / "safety_primary.csv")
        if primary.empty:  # e.g. one short cell: its equipped vehicles departed before the period
            s.text(
                "Safety, primary population: no seed has a primary population in both methods of "
                "a comparison (no equipped vehicle departed within the measured period)."
            )
        else:
            s.table(
                primary,
                "Safety, primary population (the equipped vehicles whose scheduled departure "
                "lies in the measured period: fixed by the demand, the same ids in every "
                "method's run, paired by id): differences of the share with max DRAC above "
                "2.4 / 3 m/s² (as follower, and of the follower behind it) and of mean max "
                "deceleration / jerk.",
            )
        counts = pd.read_csv(inp.table3_dir / "counts.csv")
        keep = [c for c in counts.columns if not c.endswith("_ci95")]
        s.table(
            counts[keep],
            "Per-cell means: collisions, teleports, emergency brakes, ego-steps "
            "evaluated and warned, reactions, warning rate.",
        )
        for name, caption in (
            ("fig14_max_drac.png", "Fig. 14: max DRAC per method, primary population."),
            ("fig15_decel_jerk.png", "Fig. 15: max deceleration and max jerk per method."),
        ):
            if (inp.table3_dir / name).exists():
                s.png((inp.table3_dir / name).read_bytes(), caption)
        ssm = inp.ssm_check_dir / "ssm_check.json"
        if ssm.exists():
            data = _json(ssm)
            s.table(
                pd.DataFrame([{"quantity": k, "value": v} for k, v in data.items()]),
                "Our DRAC against SUMO's SSM device on one no-warning run (flagged or not "
                "above the threshold: agreement; Spearman over vehicles both flag).",
            )

    return _section(
        "table3", "Table 3 and closed-loop safety", [(inp.table3_dir / "table3.csv", "table3")], fill
    )


def reactions_section(inp: ReportInputs) -> Section:
    def fill(s: Section) -> None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from scipy.stats import truncnorm

        summary = next(iter(sorted(Path(inp.simulations_dir).glob("lcew/p*/seed*/summary.json"))), None)
        if summary is None:
            s.missing = "no LCEW closed-loop cell (run `dvc repro simulate_lcew`)."
            return
        fits = _json(summary)
        acc = lc_accelerations(inp.extracted_dir)
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        for ax, key, values, label in (
            (axes[0], "accel_fit", acc[acc > 0], "acceleration"),
            (axes[1], "decel_fit", -acc[acc < 0], "deceleration"),
        ):
            f = fits[key]
            x = np.linspace(f["low"], f["high"], 200)
            a, b = (f["low"] - f["mean"]) / f["std"], (f["high"] - f["mean"]) / f["std"]
            ax.hist(
                values[(values >= f["low"]) & (values <= f["high"])],
                bins=40,
                density=True,
                alpha=0.5,
                label="LC processes (data)",
            )
            ax.plot(
                x,
                truncnorm.pdf(x, a, b, loc=f["mean"], scale=f["std"]),
                lw=2,
                label=f"truncated normal ({f['mean']:.2f}, {f['std']:.2f})",
            )
            ax.set_xlabel(f"{label} [m/s²]")
            ax.legend(fontsize=8)
        fig.tight_layout()
        s.figure(
            fig,
            "Fig. 13: accelerations and decelerations of the LC processes in the data, "
            "and the truncated normals a warned driver's speed reaction is drawn from.",
        )

    return _section("reactions", "Reactions (Fig. 13)", [(inp.extracted_dir, "extract")], fill)


def calibration_section(inp: ReportInputs) -> Section:
    folder = inp.calibrate_dir or Path("reports") / inp.data_name / "calibrate"

    def fill(s: Section) -> None:
        params = pd.read_csv(folder / "parameters.csv")
        s.table(
            params.drop(columns=["path"]),
            "Calibration, step by step (traffic state, then lane changes; on the default data the "
            "parameter-recovery check): each searched parameter's value in the scenario (true: "
            "the recorded one), the start, the best trial's value (distances averaged over the "
            "trial seeds), its error as a share of the search range, the span of the best "
            "quarter of trials and how often a random pick spans less (span_p); identified only "
            "when span_p < 0.05. truth_counted: the true values fitted as well as the best trial "
            "and count among the best (a sampler's trials cluster where it searched). Rows of "
            "step counts, identified measured: the demand read from the target's entry counts "
            "(per 15 min x 4), not searched.",
        )
        floor_file = folder / "noise_floor.csv"
        if floor_file.exists():
            floor = pd.read_csv(floor_file)
            s.table(
                floor,
                "Noise floor: the reference parameters (recovery: the recorded ones; the paper's "
                "site or a user's recording: the calibrated ones) simulated at other SUMO seeds, "
                "each step's distances. A best "
                "trial within the floor's mean + 2 sd cannot be told from the reference.",
            )
        s.png(
            (folder / "fig12.png").read_bytes(),
            "Fig. 12 style: per-minute speed against density in the merge area and the TTC of LC "
            "vehicles with their leaders and followers — target, start and calibrated scenario.",
        )

    return _section("calibration", "Calibration", [(folder / "parameters.csv", "calibrate")], fill)


def build_report(
    inp: ReportInputs,
    out_file: Path,
    *,
    provenance: dict[str, Any],
    figure_model: str = "stgcnn_mi",
    figure_samples: int = 2,
    heatmap_samples: int = 2,
    seed: int = 0,
) -> dict:
    """Render the page to ``out_file`` (atomically); returns which sections are complete.
    ``provenance``: the page's footer (``git_commit``, ``inputs`` as (path, hash), ``runs`` as
    (stage, count, latest run id))."""
    import jinja2

    sections = [
        recording_section(inp),
        table1_section(inp),
        adjacency_section(inp, heatmap_samples, seed),
        table2_section(inp, figure_model, figure_samples),
        warnings_section(inp),
        table3_section(inp),
        reactions_section(inp),
        calibration_section(inp),
    ]
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATE_DIR), autoescape=jinja2.select_autoescape(["html", "j2"])
    )
    html = env.get_template("index.html.j2").render(
        data_name=inp.data_name, sections=sections, provenance=provenance
    )
    with atomic_file(out_file) as tmp:
        tmp.write_text(html)
    status = {s.id: s.missing is None for s in sections}
    log.info(
        "report %s: %d of %d sections complete (%s missing), %.0f kB",
        out_file,
        sum(status.values()),
        len(status),
        ", ".join(k for k, ok in status.items() if not ok) or "none",
        len(html) / 1024,
    )
    return {
        "sections": status,
        "figures": sum(b["kind"] == "figure" for s in sections for b in s.blocks),
        "tables": sum(b["kind"] == "table" for s in sections for b in s.blocks),
    }
