"""The BSSO study: sweep, Table 3 layout, superposition estimator, criterion comparison, CLI."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from problems import several_model

import invstat
from invstat.cli.app import main
from invstat.problem import registry
from invstat.statics.plan import PLAN_KEYS, PLAN_SEGMENTS
from invstat.studies.bsso import (
    PAPER_RANGES,
    SWEEP_GRID,
    compare_criteria,
    muscle_columns,
    percent_change,
    planned_combinations,
    random_combinations,
    run_bsso,
    seeded_combinations,
    single_displacements,
    superposition_estimate,
)

MODEL = invstat.load_model("default")
NAMES = list(MODEL.muscles)
TABLE3_COLUMNS = ["SMw", "DMw", "MPw", "ATw", "MTw", "PTw",
                  "SMb", "DMb", "MPb", "ATb", "MTb", "PTb"]


@pytest.fixture(scope="module")
def study():
    return run_bsso(MODEL, "spring", n_random=200, progress=False)


def _pct(plan):
    F0 = invstat.solve(MODEL).x
    return 100.0 * (invstat.solve(MODEL, plan=plan).x - F0) / F0


# -- plans ----------------------------------------------------------------------------------
def test_single_displacements_are_the_papers_81_cases():
    cases = single_displacements()
    assert len(cases) == 81
    assert cases.index[0] == "S0" and (cases[list(PLAN_KEYS)].iloc[0] == 0).all()
    nonzero = (cases[list(PLAN_KEYS)] != 0).sum(axis=1).to_numpy()
    assert nonzero[0] == 0 and (nonzero[1:] == 1).all()
    counts = cases["parameter"].iloc[1:].value_counts()
    assert dict(counts) == dict.fromkeys(PLAN_KEYS, 10)
    dtr = cases.loc[cases["parameter"] == "dtr", "dtr"].to_numpy()
    np.testing.assert_array_equal(dtr, [-10, -8, -6, -4, -2, 2, 4, 6, 8, 10])
    yaw = cases.loc[cases["parameter"] == "yaw_left", "yaw_left"].to_numpy()
    np.testing.assert_array_equal(yaw, [-5, -4, -3, -2, -1, 1, 2, 3, 4, 5])
    with pytest.raises(invstat.PlanError, match="valid keys are"):
        single_displacements(["dtr", "tilt"])


def test_combinations_are_seeded_and_in_the_papers_ranges():
    a, b = random_combinations(50, seed=7), random_combinations(50, seed=7)
    pd.testing.assert_frame_equal(a, b)
    assert not random_combinations(50, seed=8).equals(a)
    for key, (lo, hi) in PAPER_RANGES.items():
        assert a[key].between(lo, hi).all()
        assert a[key].std() > 0.2 * (hi - lo) / np.sqrt(12)  # really spread over the range
    planned = planned_combinations()
    assert list(planned.index) == ["P1", "P2", "P3", "P4", "P5"]
    assert (planned["dtr"] > 0).sum() == 3 and (planned["dtr"] < 0).sum() == 2
    for key, grid in SWEEP_GRID.items():  # planned values sit on the sweep grid
        assert planned[key].isin(list(grid)).all(), key
    seeded = seeded_combinations()
    assert list(seeded["kind"]) == ["planned"] * 5 + ["random"] * 5
    pd.testing.assert_frame_equal(seeded.iloc[5:][list(PLAN_KEYS)],
                                  random_combinations(5, 2021))
    with pytest.raises(invstat.InputError, match="whole number from 0 to"):
        random_combinations(-1)


def test_table3_columns_follow_the_bite_side():
    cols = muscle_columns(MODEL)
    assert list(cols.values()) == TABLE3_COLUMNS
    assert cols["superficial_masseter_right"] == "SMw"  # right molar bite: right = working
    assert cols["medial_pterygoid_left"] == "MPb"
    # a left bite swaps working and balancing
    data = MODEL.to_dict()
    for ld in data["loads"].values():
        ld["point"][0] = -ld["point"][0]
    left = muscle_columns(invstat.model_from_dict(data))
    assert left["superficial_masseter_left"] == "SMw"
    assert list(left.values()) == TABLE3_COLUMNS
    # other models keep their muscle names
    other = muscle_columns(several_model())
    assert sorted(other) == sorted(other.values()) == ["a", "b", "c", "d"]


# -- the sweep on the bundled model ----------------------------------------------------------
def test_table3_matches_independent_solves(study):
    t = study.table3
    assert list(t.columns) == TABLE3_COLUMNS
    assert len(t) == 8 * 11  # every parameter with its 0 row
    order = [NAMES.index(n) for n in study.columns]
    for key, value in (("dtr", 10.0), ("drot", -3.0), ("yaw_right", 5.0), ("roll_left", -2.0)):
        np.testing.assert_allclose(t.loc[(key, value)].to_numpy(), _pct({key: value})[order],
                                   rtol=1e-10, atol=1e-10)
        assert (t.loc[(key, 0.0)] == 0).all()
    np.testing.assert_allclose(study.forces.loc["S0"].to_numpy(), invstat.solve(MODEL).x,
                               rtol=1e-12)


def test_translation_raises_and_lowers_every_elevator(study):
    t = study.table3
    assert (t.loc[("dtr", 10.0)] > 10).all()
    assert (t.loc[("dtr", -10.0)] < -10).all()
    # monotone in dtr for every muscle
    d = t.xs("dtr", level="parameter")
    assert (np.diff(d.to_numpy(), axis=0) > 0).all()
    # measured on the bundled ArtiSynth geometry (the paper, on Synbone: -21.69 .. 26.11)
    assert t.loc[("dtr", 10.0), "SMw"] == pytest.approx(17.87, abs=0.01)
    assert t.loc[("dtr", -10.0), "SMw"] == pytest.approx(-16.55, abs=0.01)


@pytest.mark.parametrize("key", PLAN_KEYS)
def test_unmoved_muscles_change_by_the_same_percentage(study, key):
    """Linear springs on a hinge: F_i = c_i m_i theta, so a muscle whose moment arm the plan
    does not touch changes by theta'/theta - 1, the same for all of them (the paper's Table 3
    shows it to 0.05 percentage points)."""
    seg = PLAN_SEGMENTS[key]
    unmoved = [study.columns[n] for n, m in MODEL.muscles.items() if m.segment != seg]
    moved = [study.columns[n] for n, m in MODEL.muscles.items() if m.segment == seg]
    sub = study.table3.xs(key, level="parameter")[unmoved]
    spread = (sub.max(axis=1) - sub.min(axis=1)).to_numpy()
    assert spread.max() <= 0.05
    # ... and the moved ones do differ from them somewhere (the test can fail)
    top = sub.index.max()
    assert max(abs(study.table3.loc[(key, top), c] - sub.loc[top].mean()) for c in moved) > 0.1


def test_medial_pterygoid_under_translation(study):
    """The medial pterygoid (on the distal segment) is the muscle the translation moves.

    Under advancement it changes least, as in the paper. Under setback it changes *most* on
    this geometry: its moment arm about the condylar axis hardly changes with dtr (20.9 mm at
    dtr = 0, 20.6 mm at +10), whereas the paper's rows imply a fall of about 15 % per 10 mm
    (see docs/paper-reproduction.md). The test pins both facts.
    """
    t = study.table3
    mp = ["MPw", "MPb"]
    rest = [c for c in TABLE3_COLUMNS if c not in mp]
    for v in (4.0, 6.0, 8.0, 10.0):
        assert t.loc[("dtr", v), mp].abs().max() < t.loc[("dtr", v), rest].abs().min()
    for v in (-2.0, -4.0, -6.0, -8.0, -10.0):
        assert t.loc[("dtr", v), mp].abs().min() > t.loc[("dtr", v), rest].abs().max()
    # under distal rotation the medial pterygoid changes least in both directions (as the paper)
    for v in (-5.0, -3.0, 3.0, 5.0):
        assert t.loc[("drot", v), mp].abs().max() < t.loc[("drot", v), rest].abs().min()


# -- superposition ---------------------------------------------------------------------------
def test_superposition_full_solves_are_independent_solves(study):
    combos = study.combinations
    ten = combos[combos["kind"].isin(["planned", "random"])]
    assert len(ten) == 10
    order = [NAMES.index(n) for n in study.columns]
    F0 = invstat.solve(MODEL).x
    for case, row in ten.iterrows():
        plan = {k: float(row[k]) for k in PLAN_KEYS}
        full = invstat.solve(MODEL, plan=plan).x
        np.testing.assert_allclose(study.full.loc[case].to_numpy(), full[order], rtol=1e-12)
        # estimate = F0 + sum of the exact single-displacement differences (an independent sum;
        # off-grid values differ from the cubic interpolation by < 1e-6 relative)
        est = F0 + sum(invstat.solve(MODEL, plan={k: v}).x - F0 for k, v in plan.items() if v)
        rtol = 1e-12 if row["kind"] == "planned" else 1e-6
        np.testing.assert_allclose(study.estimate.loc[case].to_numpy(), est[order], rtol=rtol)
        np.testing.assert_allclose(study.error.loc[case].to_numpy(),
                                   100 * (est - full)[order] / full[order], atol=1e-4)


def test_superposition_errors_of_the_ten_combinations(study):
    """Measured: planned max 0.23 %, random max 0.76 % (the paper: max 1.2 %)."""
    err = study.max_error_pct
    assert 0.05 < err["planned"] < 0.3
    assert 0.3 < err["random"] < 1.0
    assert study.agrees_with_paper
    # the larger sample goes beyond the paper's bound on this geometry
    assert err["random_200"] > 1.2
    assert study.share_within()["random_200"] < 1.0
    s = study.error_summary
    assert s.loc[("planned", "p95_abs_pct"), "all_muscles"] <= err["planned"]
    assert set(s.index.get_level_values("statistic")) >= {"max_abs_pct", "p95_abs_pct",
                                                          "share_below_0.1_pct"}


def test_estimator_is_exact_for_single_displacements(study):
    cases = study.cases
    F = study.forces.to_numpy()
    single = cases.iloc[1:][list(PLAN_KEYS)]
    np.testing.assert_allclose(superposition_estimate(cases, F, single), F[1:], rtol=1e-13)
    zero = pd.DataFrame([dict.fromkeys(PLAN_KEYS, 0.0)])
    np.testing.assert_array_equal(superposition_estimate(cases, F, zero)[0], F[0])
    # off-grid single values: only the interpolation error (cubic << linear)
    off = pd.DataFrame([{"drot": 2.5}, {"pitch_left": -3.3}, {"dtr": 5.0}]).fillna(0.0)
    exact = np.array([invstat.solve(MODEL, plan=r).x for r in off.to_dict("records")])
    for interp, tol in (("cubic", 1e-6), ("linear", 1e-3)):
        est = superposition_estimate(cases, F, off, interpolation=interp)
        np.testing.assert_allclose(est, exact, rtol=tol)
    with pytest.raises(invstat.PlanError, match="outside the swept range"):
        superposition_estimate(cases, F, pd.DataFrame([{"dtr": 12.0}]))
    with pytest.raises(invstat.PlanError, match="not in the single-displacement sweep"):
        superposition_estimate(cases.iloc[:11], F[:11], pd.DataFrame([{"drot": 1.0}]))
    with pytest.raises(invstat.PlanError, match="'cubic' or 'linear'"):
        superposition_estimate(cases, F, off, interpolation="quadratic")


def test_superposition_error_is_the_mixed_second_order_term(study):
    """f(a+b) - f(0) - [f(a)-f(0)] - [f(b)-f(0)] = a b d2f/dadb + O(3): halving both
    displacements divides the error by about 4."""
    cases, F = study.cases, study.forces.to_numpy()
    big = {"dtr": 4.0, "pitch_right": 2.0}
    small = {"dtr": 2.0, "pitch_right": 1.0}
    errs = []
    for plan in (big, small):
        est = superposition_estimate(cases, F, pd.DataFrame([plan]))[0]
        errs.append(est - invstat.solve(MODEL, plan=plan).x)
    i = int(np.argmax(np.abs(errs[1])))
    assert errs[0][i] / errs[1][i] == pytest.approx(4.0, rel=0.1)


# -- models the sweep must cope with ---------------------------------------------------------
def test_model_without_a_pivot_skips_those_keys():
    data = MODEL.to_dict()
    del data["segments"]["proximal_left"]["pivot"]
    s = run_bsso(invstat.model_from_dict(data), n_random=0, progress=False)
    assert set(s.skipped_keys) == {"yaw_left", "pitch_left", "roll_left"}
    assert "has no pivot" in s.skipped_keys["yaw_left"]
    assert len(s.cases) == 51
    assert (s.combinations[["yaw_left", "pitch_left", "roll_left"]] == 0).all().all()
    assert "skipped plan key yaw_left" in s.summary()


def test_unknown_criterion_is_a_clear_error():
    with pytest.raises(invstat.UnknownCriterionError, match="available criteria"):
        run_bsso(MODEL, "no_such_criterion", n_random=0, progress=False)


# -- criterion comparison --------------------------------------------------------------------
class _MinSquares(invstat.Criterion):
    """min sum F^2 subject to G F = h with F free in sign: F = G^T (G G^T)^-1 h."""

    name = "test_min_squares"
    description = "test: least squares on the reduced equilibrium"

    def solve(self, eq, p):
        s = eq.numeric(p)
        F = s.G.T @ np.linalg.solve(s.G @ s.G.T, s.h)
        return invstat.result_from_forces(eq, p, F, criterion=self.name)


class _Broken(invstat.Criterion):
    name = "test_needs_something"
    description = "test: cannot run on this model"

    def solve(self, eq, p):
        raise invstat.ModelFileError("this criterion needs a [tendons] table",
                                     file="<test>", table="tendons", key="x")


class _TopMuscle(invstat.Criterion):
    """All of the moment on the muscle with the largest moment arm (min sum F on a hinge)."""

    name = "test_top_muscle"
    description = "test: one muscle carries the load"

    def solve(self, eq, p):
        s = eq.numeric(p)
        j = int(np.argmax(s.G[0]))
        F = np.zeros(eq.n_muscles)
        F[j] = s.h[0] / s.G[0, j]
        return invstat.result_from_forces(eq, p, F, criterion=self.name)


def test_unrecruited_muscles_have_no_percentage(monkeypatch):
    monkeypatch.setitem(registry._RUNTIME, _TopMuscle.name, _TopMuscle)
    s = run_bsso(MODEL, "test_top_muscle", n_random=10, progress=False)
    F0 = s.forces.loc["S0"]
    top = F0.idxmax()
    label = s.columns[top]
    assert (F0.drop(top) == 0).all()
    assert s.table3.drop(columns=label).isna().all().all()
    assert s.table3[label].notna().all()
    assert np.isfinite(s.error_summary["all_muscles"]).all()
    e = s.error.to_numpy()
    assert np.isfinite(e[~np.isnan(e)]).all()  # no inf from a zero full-solve force
    # where the full solve recruits nobody but the top muscle, the others have no error
    only_top = (s.full.drop(columns=label) == 0).all(axis=1)
    assert only_top.any()
    assert s.error.loc[only_top].drop(columns=label).isna().all().all()


@pytest.fixture
def registered(monkeypatch):
    monkeypatch.setitem(registry._RUNTIME, _MinSquares.name, _MinSquares)
    monkeypatch.setitem(registry._RUNTIME, _Broken.name, _Broken)
    yield


def test_comparison_runs_every_registered_criterion(registered, tmp_path):
    comp = compare_criteria(MODEL, n_random=0, progress=False)
    assert set(comp.studies) | set(comp.skipped) == set(invstat.available_criteria())
    assert {"spring", "test_min_squares"} <= set(comp.studies)
    assert "test_needs_something" in comp.skipped
    assert "[tendons]" in comp.skipped["test_needs_something"]
    # the small criterion's sweep against a hand computation: F_i proportional to m_i
    order = [NAMES.index(n) for n in muscle_columns(MODEL)]
    eq = invstat.equilibrium(MODEL)

    def forces(plan):
        s = eq.numeric(eq.parameter_vector(plan))
        return (s.G.T @ np.linalg.solve(s.G @ s.G.T, s.h))

    F0, F1 = forces(None), forces({"dtr": 6.0})
    t = comp.studies["test_min_squares"].table3
    np.testing.assert_allclose(t.loc[("dtr", 6.0)].to_numpy(), (100 * (F1 - F0) / F0)[order],
                               rtol=1e-9)
    # the spread of two criteria is |spring - min_squares|, entry by entry (NaN where either
    # change is undefined); over all criteria it is at least that
    pair = comp.spread(["spring", "test_min_squares"])
    diff = (comp.studies["spring"].table3 - t).abs()
    assert pair.shape == diff.shape and pair.notna().to_numpy().any()
    np.testing.assert_allclose(pair.to_numpy(), diff.reindex_like(pair).to_numpy(), atol=1e-12)
    sp = comp.spread()
    assert (sp.to_numpy() >= 0).all() and sp.loc[("dtr", 6.0)].max() > 0.01
    assert (sp.reindex_like(pair).to_numpy() >= pair.to_numpy() - 1e-12)[pair.notna()].all()
    # the energy theorem through the whole study: min_energy = spring when no spring is
    # compressed (only if both are registered)
    if {"spring", "min_energy"} <= set(comp.studies):
        np.testing.assert_allclose(comp.studies["min_energy"].table3.to_numpy(),
                                   comp.studies["spring"].table3.to_numpy(), atol=1e-5)
    summ = comp.summary_table()
    assert "superposition_max_pct_planned" in summ.columns
    paths = comp.write(tmp_path, figures=False)
    assert (tmp_path / "criteria" / "spread.csv") in paths
    skipped = pd.read_csv(tmp_path / "criteria" / "skipped.csv")
    assert "test_needs_something" in set(skipped["criterion"])
    assert "skipped test_needs_something" in comp.summary()


def test_comparison_of_named_criteria_only():
    comp = compare_criteria(MODEL, ["spring", "no_such_criterion"], n_random=0,
                            progress=False)
    assert list(comp.studies) == ["spring"]
    assert "UnknownCriterionError" in comp.skipped["no_such_criterion"]


# -- output ----------------------------------------------------------------------------------
def test_write_csv_and_png_atomically(study, tmp_path):
    paths = study.write(tmp_path)
    names = {p.name for p in paths}
    assert {"table3.csv", "forces.csv", "combinations.csv", "superposition.csv",
            "superposition_summary.csv", "summary.txt", "sweep.png",
            "superposition.png"} <= names
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind
    back = pd.read_csv(tmp_path / "table3.csv", index_col=[0, 1])
    np.testing.assert_allclose(back.to_numpy(), study.table3.to_numpy(), atol=1e-4)
    for png in ("sweep.png", "superposition.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    sup = pd.read_csv(tmp_path / "superposition.csv")
    assert len(sup) == len(study.combinations) * 12


def test_progress_bar_changes_nothing_and_is_silent_off_a_terminal(study, capsys):
    with_bar = run_bsso(MODEL, n_random=0, progress=True)
    capsys.readouterr()
    quiet = run_bsso(MODEL, n_random=0, progress=None)  # not a terminal under pytest: silent
    assert capsys.readouterr().err == ""
    pd.testing.assert_frame_equal(with_bar.table3, quiet.table3)
    pd.testing.assert_frame_equal(quiet.table3, study.table3)
    seen = []
    from invstat.studies.bsso import _progress

    with _progress(5, "x", False) as advance:
        advance(2)
        seen.append("ran")
    assert seen == ["ran"]


def test_criterion_that_cannot_run_on_the_model_is_skipped(capsys, monkeypatch):
    comp = compare_criteria("dynjaw", ["spring"], n_random=0, progress=False)
    assert comp.studies == {}
    assert "needs a stiffness for every muscle" in comp.skipped["spring"]
    # `--criterion all` with nothing that can run: exit 2 (registry narrowed to keep it fast)
    monkeypatch.setattr(registry, "available_criteria", lambda: ["spring"])
    assert main(["study", "bsso", "dynjaw", "-c", "all", "--n-random", "0"]) == 2
    out = capsys.readouterr()
    assert "[muscles.*]" in out.out  # the reason is printed verbatim (no markup eaten)
    assert main(["study", "bsso", "dynjaw", "-q"]) == 2
    assert "stiffness" in capsys.readouterr().err


def test_cli_study_bsso(tmp_path, capsys):
    out = tmp_path / "bsso"
    assert main(["study", "bsso", "--out", str(out), "--n-random", "20", "--no-figures"]) == 0
    text = capsys.readouterr().out
    assert "criterion spring" in text and "SMw" in text and "superposition" in text
    t = pd.read_csv(out / "table3.csv", index_col=[0, 1])
    assert list(t.columns) == TABLE3_COLUMNS
    assert t.loc[("dtr", 10.0), "SMw"] == pytest.approx(17.87, abs=0.01)
    assert not (out / "sweep.png").exists()
    assert main(["study", "bsso", "default", "-c", "nope", "-q"]) == 2
    assert "unknown criterion 'nope'" in capsys.readouterr().err
    assert main(["study", "bsso", "--n-random", "-3", "-q"]) == 2


def test_cli_study_all_criteria(registered, tmp_path, capsys, monkeypatch):
    # every registered criterion is exercised in test_comparison_runs_every_registered_criterion;
    # here only the command's wiring, on a narrowed registry to keep it fast
    monkeypatch.setattr(registry, "available_criteria",
                        lambda: ["spring", "test_min_squares", "test_needs_something"])
    out = tmp_path / "all"
    assert main(["study", "bsso", "--criterion", "all", "--out", str(out), "--n-random", "0",
                 "-q", "--no-figures"]) == 0
    assert capsys.readouterr().out == ""
    assert (out / "spring" / "table3.csv").exists()
    assert (out / "test_min_squares" / "table3.csv").exists()
    summary = pd.read_csv(out / "criteria" / "summary.csv", index_col=0)
    assert set(summary.index) == {"spring", "test_min_squares"}
    skipped = pd.read_csv(out / "criteria" / "skipped.csv")
    assert list(skipped["criterion"]) == ["test_needs_something"]


def test_percent_change_per_row_reference_is_the_one_row_rule():
    """A state 0 per row (the superposition errors) is the one-reference rule row by row: its
    own scale for the zero-force threshold, NaN for a row without a finite entry."""
    rng = np.random.default_rng(3)
    ref = rng.normal(size=(6, 5)) * 100.0
    ref[1] = np.nan
    ref[2, :2] = np.nan
    ref[3, 4] = 1e-9  # below the threshold of its own row's scale: NaN
    ref[4, 0] = np.inf
    F = ref + rng.normal(size=ref.shape)
    got = percent_change(F, ref)
    for i in range(ref.shape[0]):
        np.testing.assert_array_equal(got[i], percent_change(F[i:i + 1], ref[i])[0])
    assert np.isnan(got[1]).all() and np.isnan(got[3, 4]) and np.isfinite(got[3, :4]).all()
    assert np.isnan(got[4]).all()  # an infinite state 0 sets the row's scale: nothing passes
