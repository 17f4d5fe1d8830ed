"""Each stage's headline: the few numbers a user compares across experiments, as the flat
``metrics_file`` DVC shows (``dvc metrics diff``, ``dvc exp show --only-changed``). Everything
else a stage measures goes to its ``summary_file`` (read by the report, logged to MLflow):
DVC draws one column per metric, and hundreds of columns fit no terminal."""

from __future__ import annotations

import math
from typing import Mapping

#: significant digits shown: the columns stay narrow; the summary files keep every digit
DIGITS = 4


def _short(value: float) -> float | int:
    if isinstance(value, int) or float(value).is_integer():
        return int(value)
    return float(f"{value:.{DIGITS}g}")


def pick(values: Mapping[str, object], names: Mapping[str, str]) -> dict[str, float | int]:
    """``{headline name: values[source key]}`` for the sources present and finite."""
    out = {}
    for name, key in names.items():
        v = values.get(key)
        if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
            out[name] = _short(v)
    return out


#: the recording's and the extraction's yield: how many lane changes there are to learn from
#: (one number each: with every headline number changed, `dvc exp show` must fit 200 columns)
RECORD = {"lane_changes": "lane_changes_mainline"}
EXTRACT = {"lc_events": "lc_events"}


def short_model(name: str) -> str:
    """``stgcnn_mi`` -> ``mi``: the kernel names the variant (the backbone is shared)."""
    return name.removeprefix("stgcnn_")


#: the warners in the headline beside LCEW's own: the constant-velocity predictor's and TTC
BASELINE_WARNERS = ("cv", "ttc")


def evaluation(
    table2: Mapping[str, float], warnings: Mapping[str, float | None], warner: str, horizon: int
) -> dict:
    """ADE at the longest horizon evaluated (all ROI vehicles) per model and the constant-
    velocity row; the ego-level Matthews correlation (the warning table's ``mcc``) of LCEW's warner
    (``warner``, the registered predictor) and of the CV and TTC warners at the warning
    ``horizon``."""
    rows = [k.split("/") for k in table2]
    horizons = [int(h[1:]) for m, h, v, metric in rows if metric == "ade"]
    names = {}
    if horizons:
        h = max(horizons)
        models = sorted({m for m, hh, v, metric in rows if hh == f"h{h}" and m != "ca"})
        names = {f"ade{h}_{short_model(m)}": f"{m}/h{h}/all/ade" for m in models}
    out = pick(table2, names)
    # read, not recomputed: the warning table has it (lcew.risk.warning_scores.matthews)
    mcc = {f"mcc_{short_model(w)}": f"h{horizon}/{w}/ego/all/mcc" for w in (warner, *BASELINE_WARNERS)}
    out.update(pick(warnings, mcc))
    return out


#: the throughput comparison of Table 3 in the headline (the others are in its summary)
TABLE3_COMPARISONS = ("lcew_minus_none",)


def table3(summary: Mapping[str, float]) -> dict:
    """Table 3's throughput differences (vehicles) per penetration, ``lcew-none_p05`` for
    LCEW minus no warning at 5 %."""
    names = {}
    for key in summary:
        pen, _, comparison = key.partition("/")
        if comparison in TABLE3_COMPARISONS:
            a, b = comparison.split("_minus_")
            names[f"{a}-{b}_p{round(100 * float(pen[1:])):02d}"] = key
    return pick(summary, dict(sorted(names.items())))
