"""Table 3's statistics fixed before the run: Holm, the sign test, the paired t test, the
cluster bootstrap over seeds, the population drawn from the demand and the endpoint families."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from lcew.errors import ConfigError
from lcew.simulation.comparison import (
    PopulationRule,
    claims_from_config,
    endpoint_tables,
    outlier_cells,
    primary_population,
)
from lcew.simulation.inference import (
    claim_test,
    claim_verdict,
    cluster_bootstrap,
    holm,
    paired_seed_test,
    sign_test,
    verdict,
)


def test_holm_steps_down_and_keeps_the_order():
    # sorted 0.005, 0.01, 0.03, 0.04 times 4, 3, 2, 1 -> 0.02, 0.03, 0.06, 0.04 -> running max
    adjusted = holm([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(adjusted, [0.03, 0.06, 0.06, 0.02])
    assert np.isnan(holm([0.2, np.nan])[1]) and holm([0.2, np.nan])[0] == pytest.approx(
        0.2
    )  # NaN not counted
    assert holm([0.9, 0.8, 0.7]).max() <= 1.0


def test_paired_seed_test_is_the_paired_t_test_with_a_sign_test_beside_it():
    a = np.array([600.0, 612, 590, 640, 605, 598])
    b = np.array([590.0, 600, 595, 610, 600, 590])
    r = paired_seed_test(a - b)
    assert r["p"] == pytest.approx(stats.ttest_rel(a, b).pvalue)
    assert (r["seeds_up"], r["seeds_down"]) == (5, 1)
    assert r["p_sign"] == pytest.approx(stats.binomtest(5, 6, 0.5).pvalue)
    assert sign_test([1.0, 2.0, 0.0, -1.0]) == (2, 1, pytest.approx(1.0))  # ties dropped
    assert r["mde"] > 0 and r["seeds"] == 6


def test_seeds_that_all_differ_by_the_same_count_are_not_a_decided_difference():
    """Two seeds with one emergency brake fewer each: no spread, so no t test; the p is the sign
    test's (0.5 for 2 seeds of one sign), not 0 (which made Holm call it "lower"); 8 seeds of
    one sign are unlikely by chance (p = 2 / 2^8)."""
    two = paired_seed_test(np.array([-1.0, -1.0]))
    assert two["p"] == pytest.approx(0.5) and verdict(two["difference"], two["p"]) == "cannot tell"
    eight = paired_seed_test(np.full(8, -1.0))
    assert eight["p"] == pytest.approx(2 / 2**8) and verdict(eight["difference"], eight["p"]) == "lower"
    assert np.isnan(paired_seed_test(np.array([-1.0]))["p"])


def test_the_cluster_bootstrap_is_wider_than_treating_events_as_independent():
    rng = np.random.default_rng(3)
    # 8 seeds, 60 events each, a seed effect of sd 1 and event noise of sd 0.2
    clusters = [rng.normal(rng.normal(0, 1), 0.2, 60) for _ in range(8)]
    mean, lo, hi = cluster_bootstrap(clusters, 2000, seed=0)
    pooled = np.concatenate(clusters)
    assert mean == pytest.approx(pooled.mean())
    naive = 2 * 1.96 * pooled.std(ddof=1) / np.sqrt(len(pooled))
    assert hi - lo > 3 * naive
    assert lo < mean < hi
    assert np.isnan(cluster_bootstrap([np.ones(5)], 100, 0)[1])  # one seed: no interval


def test_verdicts_follow_the_adjusted_p():
    assert verdict(-2.0, 0.01) == "lower" and verdict(3.0, 0.049) == "higher"
    assert verdict(3.0, 0.2) == "cannot tell" and verdict(3.0, np.nan) == "cannot tell"


def test_a_claim_is_ruled_out_only_where_the_seeds_reach_past_it():
    """The claim is the null, a smaller effect the alternative: one-sided against the claim's
    direction, the t test's p to the digit; "cannot tell" against 0 and "ruled out" against the
    claim can hold at once, and a difference beyond the claim never rules it out."""
    short = np.array([-20.0, 5.0, -30.0, 10.0, -15.0, -8.0])  # throughput, claimed +40
    p = claim_test(short, 40.0)
    assert p == pytest.approx(stats.ttest_1samp(short, 40.0, alternative="less").pvalue)
    assert p < 0.01 and verdict(short.mean(), paired_seed_test(short)["p"]) == "cannot tell"
    assert claim_test(short, 1.0) > 0.05  # a +1 claim: within the seeds' spread
    # a claimed reduction (-0.4) against differences near 0: ruled out; reached: not
    assert claim_test(np.array([0.05, -0.1, 0.12, 0.0]), -0.4) < 0.05
    assert claim_test(np.array([-0.5, -0.6, -0.45, -0.55]), -0.4) > 0.5
    # no spread: the exact sign test of the seeds short of the claim (8 of 8: 1 / 2^8)
    assert claim_test(np.full(8, 1.0), 3.0) == pytest.approx(1 / 2**8)
    assert claim_test(np.full(8, 4.0), 3.0) == pytest.approx(1.0)
    assert np.isnan(claim_test(np.array([1.0]), 3.0)) and np.isnan(claim_test(short, np.nan))
    assert claim_verdict(0.01) == "ruled out" and claim_verdict(0.2) == "not ruled out"
    assert claim_verdict(np.nan) == ""


def test_claims_in_the_config_are_checked_by_field():
    primary = ("max_drac", "throughput")
    ok = claims_from_config({"max_drac": -0.5, "throughput": {0.05: 0.027, 0.25: 0.048}}, primary)
    assert ok == {"max_drac": -0.5, "throughput": {0.05: 0.027, 0.25: 0.048}}
    for raw, field in (
        ({"max_dracc": -0.5}, "endpoints.claims.max_dracc"),
        ({"throughput": {1.5: 0.1}}, "endpoints.claims.throughput.1.5"),
        ({"throughput": {0.05: "more"}}, "endpoints.claims.throughput.0.05"),
        ({"max_drac": 0}, "endpoints.claims.max_drac"),
    ):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            claims_from_config(raw, primary)


def _schedule():
    """a, b: equipped LC vehicles by design departing in the window; k: a lane keeper; late:
    equipped, but scheduled after the window."""
    return pd.DataFrame(
        {
            "vehicle": ["main.a", "ramp.b", "main.k", "main.late"],
            "depart_s": [310.0, 320.0, 330.0, 1190.0],
            "edge": ["main_in", "ramp", "main_in", "main_in"],
            "lane": [0, 1, 0, 1],
            "speed_factor": 1.0,
            "equip_draw": [0.0, 0.0, 1.0, 0.0],
        }
    )


#: what a cell's all_vehicles.parquet holds besides the outcomes a test varies
CALM = {"max_drac_as_leader": 0.0, "min_ttc_as_leader": np.inf, "max_decel": 1.0, "max_jerk": 1.0}


def _run(ttc_a, ttc_b, lc_a, lc_b):
    """One run's vehicles of :func:`_schedule`: a and b with the TTCs and lane changes given;
    the keeper and the late one in deep conflict (they must not count)."""
    ids = _schedule()
    return ids[["vehicle", "equip_draw"]].assign(
        max_drac=[0.5, 0.5, 4.0, 4.0],
        min_ttc=[ttc_a, ttc_b, 0.5, 0.5],
        lc=[lc_a, lc_b, False, True],
        origin=["mainline", "ramp", "mainline", "mainline"],
        **CALM,
    )


def test_the_population_comes_from_the_demand_and_the_endpoints_form_two_families():
    seeds = (1, 2, 3, 4)
    vehicles, insertions, rows = {}, {}, []
    for s in seeds:
        # no warning: a in conflict (TTC 1.0) and changes lane, b neither; under LCEW a keeps
        # its lane (it leaves the "LC vehicles of the run"), both are out of conflict
        vehicles[("none", 0.25, s)] = _run(1.0, 4.0, True, False)
        vehicles[("lcew", 0.25, s)] = _run(4.0, 4.0, False, False)
        for w in ("none", "lcew"):
            insertions[(w, 0.25, s)] = _schedule()
            rows.append(
                {
                    "warning": w,
                    "penetration": 0.25,
                    "seed": s,
                    "throughput": 600 + (5 * s if w == "lcew" else 0),
                    "emergency_brakes": 3,
                    "collisions": 0,
                    "hard_brakes": 5,
                    "teleports": 2 if (w, s) == ("lcew", 3) else 0,
                    "mean_speed_merge_area_mps": 0.4 if (w, s) == ("none", 4) else 5.0,
                    "longest_standstill_s": 300.0 if (w, s) == ("lcew", 2) else 100.0,
                    "measured_from_s": 300.0,
                    "measured_min": 15.0,
                }
            )
    cells = pd.DataFrame(rows)
    window = (300.0, 300.0 + 900.0 - 60.0)
    rule = PopulationRule(("mainline", "ramp"), insertions, window)
    pop = primary_population(vehicles, 1, 0.25, rule)
    assert sorted(pop) == ["main.a", "ramp.b"]  # not the keeper, not the late departure
    table, per_seed = endpoint_tables(
        cells,
        vehicles,
        rule,
        primary_comparison=("lcew", "none"),
        primary_safety="ttc_below_1_5",
        primary_efficiency="throughput",
        resamples=500,
        effects={"ttc_below_1_5": -0.25, "throughput": 0.05},
        claims={"ttc_below_1_5": -0.25, "throughput": {0.25: 0.05, 0.05: 0.5}},
    )
    prim = table[table["family"] == "primary"].set_index("outcome")
    # claimed +5 % of 600 (30) at 25 %, the seeds' +5..+20 fall short of it: ruled out; the
    # 0.05 entry is another penetration's. The TTC share fell by 0.5 in every seed, beyond the
    # claimed 0.25 x 0.5: not ruled out. Holm over the two claim tests, secondaries have none
    assert prim.loc["throughput", "claim"] == pytest.approx(30.0)
    assert prim.loc["throughput", "p_claim"] == pytest.approx(
        stats.ttest_1samp([5.0, 10.0, 15.0, 20.0], 30.0, alternative="less").pvalue
    )
    assert prim.loc["ttc_below_1_5", "claim"] == pytest.approx(-0.125)
    assert prim.loc["ttc_below_1_5", "claim_verdict"] == "not ruled out"
    np.testing.assert_allclose(prim["p_claim_holm"], holm(prim["p_claim"].to_numpy()))
    assert prim.loc["throughput", "claim_verdict"] == "ruled out"
    assert table.loc[table["family"] == "secondary", "p_claim"].isna().all()
    # sized for 5 % of the no-warning throughput (600 vehicles: 30) at the spread of the seeds
    assert prim.loc["throughput", "effect"] == pytest.approx(30.0)
    assert prim.loc["throughput", "seeds_for_80pct_power"] >= 2
    assert table.loc[table["family"] == "secondary", "seeds_for_80pct_power"].isna().all()
    assert sorted(prim.index) == ["throughput", "ttc_below_1_5"]
    assert prim.loc["ttc_below_1_5", "difference"] == pytest.approx(-0.5)  # 1 of 2 -> 0 of 2
    assert prim.loc["ttc_below_1_5", "events"] == 8 and prim.loc["ttc_below_1_5", "event_difference"] == -0.5
    assert prim.loc["throughput", "difference"] == pytest.approx(12.5)
    assert (prim.loc["throughput", "seeds_up"], prim.loc["throughput", "seeds_down"]) == (4, 0)
    # the same -0.5 in every seed: no spread, no t test; the sign test's 2 / 2^4 decides nothing
    assert prim.loc["ttc_below_1_5", "p"] == pytest.approx(0.125)
    assert prim.loc["ttc_below_1_5", "verdict"] == "cannot tell"
    # Holm within the primary family only: its adjusted p's are those of these 2 tests
    np.testing.assert_allclose(prim["p_holm"], holm(prim["p"].to_numpy()))
    assert prim.loc["throughput", "p"] > 0
    # the LC subgroup is symmetric: a changed lane in one arm, so it is in the subgroup of both
    sub = table[(table["outcome"] == "ttc_below_1_5") & (table["population"] == "lc_subgroup")].iloc[0]
    assert sub["family"] == "secondary" and sub["events"] == 4 and sub["difference"] == pytest.approx(-1.0)
    assert set(per_seed["lc_subgroup"]) == {1} and set(per_seed["measured"]) == {2}
    named = outlier_cells(cells)
    assert sorted(named["why"]) == [
        "2 teleports",
        "deadlock (a vehicle stood 300 s)",
        "gridlock (merge-area speed 0.40 m/s)",
    ]


def test_max_drac_outcome_takes_either_role_and_caps_a_near_zero_gap():
    """Per vehicle the larger of its max DRAC as follower and as leader, at most DRAC_CAP: one
    encounter at a near-zero gap (DRAC 1e4) moves a run's mean by the cap, not by 1e4."""
    from lcew.simulation.comparison import DRAC_CAP, vehicle_outcomes

    v = pd.DataFrame(
        {
            "max_drac": [0.4, 2.0, 1e4, np.nan],
            "max_drac_as_leader": [1.1, 0.3, 0.0, 0.5],
            "min_ttc": np.inf,
            "min_ttc_as_leader": np.inf,
            "max_decel": 1.0,
            "max_jerk": 1.0,
        }
    )
    got = vehicle_outcomes()["max_drac"](v)
    np.testing.assert_allclose(got, [1.1, 2.0, DRAC_CAP, 0.5])


def test_seeds_for_power_is_the_first_n_whose_mde_reaches_the_effect():
    from lcew.simulation.inference import seeds_for_power

    n = seeds_for_power(10.0, 10.0)
    mde = lambda k: (stats.t.ppf(0.975, k - 1) + stats.t.ppf(0.8, k - 1)) * 10.0 / np.sqrt(k)  # noqa: E731
    assert mde(n) <= 10.0 < mde(n - 1)
    assert 3.0 < seeds_for_power(10.0, 5.0) / n < 4.5  # half the effect: about four times the seeds
    assert np.isnan(seeds_for_power(0.0, 5.0)) and np.isnan(seeds_for_power(10.0, 0.0))


# -- the DRAC tail by peaks over threshold ---------------------------------------------------


def _tail_sample(rng, n, share, shape=0.2, scale=0.5, threshold=1.0):
    """Values below ``threshold`` but for a ``share`` whose excesses are GPD(shape, scale)."""
    from scipy import stats

    x = rng.uniform(0, threshold, n)
    k = rng.random(n) < share
    x[k] = threshold + stats.genpareto.rvs(shape, scale=scale, size=int(k.sum()), random_state=rng)
    return x


def test_the_gpd_fit_is_scipys_to_the_bit_on_tied_rounded_and_short_samples():
    # the oracle: scipy.stats.genpareto.fit(floc=0), whose objective gpd_fit evaluates faster;
    # shapes from -0.4 (bounded support: excesses outside it are penalised) to 0.6, samples of
    # 5-80 excesses, rounded to 0.1 (DRAC rounded) and with every value twice (ties)
    from scipy import stats

    from lcew.simulation.tail import gpd_fit

    rng = np.random.default_rng(11)
    for k in range(60):
        n = int(rng.integers(5, 80))
        x = stats.genpareto.rvs(rng.uniform(-0.4, 0.6), scale=rng.uniform(0.1, 2.0), size=n, random_state=rng)
        if k % 3 == 0:
            x = np.round(x, 1)
        if k % 4 == 0:
            x = np.repeat(x[: max(n // 2, 3)], 2)
        shape, _, scale = stats.genpareto.fit(x, floc=0.0)
        assert gpd_fit(x) == (shape, scale)


def test_the_gpd_tail_recovers_a_probability_too_rare_to_count():
    """P(max DRAC > 3) = share x S_GPD(2) = 0.1 x 0.053 = 0.53 %: the fit over the ~1000
    excesses of 1 m/s² of 5 seeds x 2000 vehicles gets it (over 20 draws: mean 0.544 %, sd
    0.058 %), its seed-resampled interval covers the truth, and beyond the data, where counting
    gives 0, it still answers."""
    from scipy import stats

    from lcew.simulation.tail import pot_table, tail_estimate

    truth = 0.1 * stats.genpareto.sf(2.0, 0.2, scale=0.5)
    rng = np.random.default_rng(3)
    by_seed = {s: _tail_sample(rng, 2000, 0.1) for s in range(5)}
    est = tail_estimate(np.concatenate(list(by_seed.values())), 1.0, 3.0, 20)
    assert est["shape"] == pytest.approx(0.2, abs=0.2) and est["scale"] == pytest.approx(0.5, rel=0.3)
    assert est["p_pot"] == pytest.approx(truth, rel=0.3)
    # the seed-resampled interval: over 10 studies of 10 seeds x 1000 vehicles most cover it
    covered = 0
    for study in range(10):
        seeds = {s: _tail_sample(rng, 1000, 0.1) for s in range(10)}
        row = pot_table({("none", 0.25): seeds}, 1.0, [3.0], 20, 100, study).iloc[0]
        assert row["seeds"] == 10 and row["p_pot_ci95_low"] < row["p_pot"] < row["p_pot_ci95_high"]
        covered += bool(row["p_pot_ci95_low"] <= truth <= row["p_pot_ci95_high"])
    assert covered >= 7
    far = tail_estimate(np.concatenate(list(by_seed.values())), 1.0, 20.0, 20)
    assert far["p_empirical"] == 0.0 and 0 < far["p_pot"] < est["p_pot"]


def test_the_tail_without_enough_excesses_is_no_fit_and_infinities_count():
    from lcew.simulation.tail import tail_estimate

    rng = np.random.default_rng(0)
    few = tail_estimate(_tail_sample(rng, 200, 0.02), 1.0, 3.0, 20)
    assert np.isnan(few["p_pot"]) and "no fit" in few["note"]
    x = _tail_sample(rng, 2000, 0.1)
    with_inf = tail_estimate(np.concatenate([x, [np.inf] * 10]), 1.0, 3.0, 20)
    plain = tail_estimate(x, 1.0, 3.0, 20)
    # 10 overlapping closers (infinite DRAC) add 10 / 2010 to the tail, the fit unchanged
    assert with_inf["shape"] == pytest.approx(plain["shape"])
    assert with_inf["p_pot"] == pytest.approx((plain["p_pot"] * 2000 + 10) / 2010)


def test_the_paired_tail_comparison_sees_a_doubled_tail_and_not_an_equal_one():
    from lcew.simulation.tail import pot_comparison

    rng = np.random.default_rng(5)
    seeds = range(8)
    samples = {
        ("none", 0.25): {s: _tail_sample(rng, 500, 0.08) for s in seeds},
        ("lcew", 0.25): {s: _tail_sample(rng, 500, 0.16) for s in seeds},
        ("ttc", 0.25): {s: _tail_sample(rng, 500, 0.08) for s in seeds},
    }
    up = pot_comparison(samples, ("lcew", "none"), 1.0, [2.4], 20, 200, 0).iloc[0]
    same = pot_comparison(samples, ("ttc", "none"), 1.0, [2.4], 20, 200, 0).iloc[0]
    assert up["verdict"] == "higher" and up["ci95_low"] > 0 and up["seeds"] == 8
    assert same["verdict"] == "cannot tell" and same["ci95_low"] < 0 < same["ci95_high"]


def test_two_seeds_give_no_cluster_interval_and_no_tail_verdict():
    """Two seeds resample into 3 distinct draws: an "interval" from them excluded 0 for a tail
    difference of two seeds (the fresh-clone run's LCEW - none at 15 and 25 %); under 5 seeds
    no interval, no verdict; the point estimates stay."""
    from lcew.simulation.tail import pot_comparison, pot_table

    rng = np.random.default_rng(6)
    mean, lo, hi = cluster_bootstrap([rng.normal(0, 1, 50), rng.normal(1, 1, 50)], 500, 0)
    assert np.isfinite(mean) and np.isnan(lo) and np.isnan(hi)
    samples = {
        ("none", 0.15): {s: _tail_sample(rng, 500, 0.16) for s in (1, 2)},
        ("lcew", 0.15): {s: _tail_sample(rng, 500, 0.08) for s in (1, 2)},
    }
    row = pot_comparison(samples, ("lcew", "none"), 1.0, [2.4], 20, 200, 0).iloc[0]
    assert row["difference"] < 0 and np.isnan(row["ci95_low"]) and row["verdict"] == "cannot tell"
    table = pot_table(samples, 1.0, [2.4], 20, 200, 0)
    assert table["p_pot"].notna().all() and table["p_pot_ci95_low"].isna().all()
