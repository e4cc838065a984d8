"""Closed-form answers of every optimisation criterion on a hinge with free reactions."""

from __future__ import annotations

import numpy as np
import pytest
from problems import (
    SEVERAL,
    bite_moment,
    equilibrium_defect,
    hinge_dict,
    moment_arms,
    vertical_muscle,
)

import invstat

# four slanted muscles with distinct PCSA, max stress and stiffness, plus one behind the hinge
MUSCLES = [dict(m) for m in SEVERAL]
for m, s in zip(MUSCLES, (30.0, 45.0, 35.0, 50.0), strict=True):
    m["max_stress"] = s
NEG = {**vertical_muscle(-20.0, x=5.0, pcsa=2.5, stiffness=9.0), "name": "behind"}


def model(muscles=MUSCLES, **kw):
    return invstat.model_from_dict(hinge_dict(muscles, **kw))


def setup(muscles=MUSCLES, **kw):
    mdl = model(muscles, **kw)
    m = moment_arms(mdl)
    M = -bite_moment(mdl)  # the moment the muscles must supply about +x, N mm
    A = np.array([mu.pcsa for mu in mdl.muscles.values()])
    fmax = np.array([mu.fmax for mu in mdl.muscles.values()])
    c = np.array([mu.stiffness for mu in mdl.muscles.values()])
    return mdl, m, M, A, fmax, c


def check(res, mdl, expected, rtol=1e-6):
    assert res.status == "optimal", res.message
    np.testing.assert_allclose(res.x, expected, rtol=rtol, atol=rtol * np.max(expected))
    assert res.residual <= 1e-8
    assert equilibrium_defect(res, mdl) <= 1e-8


def test_setup_has_positive_and_negative_arms():
    _, m, M, *_ = setup([*MUSCLES, NEG])
    assert M == pytest.approx(6000.0)
    assert np.all(m[:4] > 0) and m[4] == pytest.approx(-20.0)
    assert len(set(np.round(m, 6))) == 5


def test_min_force_squared_proportional_to_moment_arm():
    mdl, m, M, *_ = setup([*MUSCLES, NEG])
    mp = np.maximum(m, 0)
    check(invstat.solve(mdl, "min_force_squared"), mdl, mp * M / np.sum(mp ** 2))


def test_min_stress_cubed_crowninshield_brand():
    mdl, m, M, A, *_ = setup([*MUSCLES, NEG])
    mp = np.maximum(m, 0)
    shape = A ** 1.5 * np.sqrt(mp)
    res = invstat.solve(mdl, "min_stress_cubed")
    assert res.solver == "dual_newton"  # the compiled solver of separable costs
    check(res, mdl, shape * M / np.sum(mp * shape))
    ref = invstat.solve(mdl, "min_stress_cubed", options={"backend": "ipopt"})
    assert ref.solver == "ipopt"
    check(ref, mdl, shape * M / np.sum(mp * shape))


@pytest.mark.parametrize("power", [1.5, 2, 3, 4.5])
def test_polynomial_activation_power(power):
    mdl, m, M, _, fmax, _ = setup([*MUSCLES, NEG])
    mp = np.maximum(m, 0)
    shape = fmax ** (power / (power - 1)) * mp ** (1 / (power - 1))
    res = invstat.solve(mdl, "polynomial", options={"p": power})
    assert res.solver == "dual_newton"
    check(res, mdl, shape * M / np.sum(mp * shape))
    backend = "clarabel" if power == 2 else "ipopt"
    ref = invstat.solve(mdl, "polynomial", options={"p": power, "backend": backend})
    assert ref.solver == backend
    check(ref, mdl, shape * M / np.sum(mp * shape))


def test_polynomial_default_power_is_two():
    assert invstat.make_criterion("polynomial").params["p"] == 2


def test_min_max_activation_equal_activation():
    mdl, m, M, _, fmax, _ = setup([*MUSCLES, NEG])
    pos = m > 0
    t = M / np.sum(m[pos] * fmax[pos])
    res = invstat.solve(mdl, "min_max_activation")
    check(res, mdl, np.where(pos, t * fmax, 0.0))
    np.testing.assert_allclose((res.x / fmax)[pos], t, rtol=1e-7)
    assert res.fun == pytest.approx(t, rel=1e-7)
    assert not res.nonunique


def test_min_force_puts_the_load_on_the_largest_moment_arm():
    mdl, m, M, *_ = setup([*MUSCLES, NEG])
    expected = np.zeros(len(m))
    expected[np.argmax(m)] = M / np.max(m)
    res = invstat.solve(mdl, "min_force")
    check(res, mdl, expected)
    assert res.fun == pytest.approx(M / np.max(m), rel=1e-8)
    assert not res.nonunique


def test_min_energy_tension_only():
    mdl, m, M, _, _, c = setup([*MUSCLES, NEG])
    mp = np.maximum(m, 0)
    lam = M / np.sum(c * mp ** 2)
    res = invstat.solve(mdl, "min_energy")
    check(res, mdl, c * mp * lam)
    # the spring model compresses the muscle behind the hinge; min_energy does not
    spring = invstat.solve(mdl, "spring")
    assert spring.x[-1] < 0 and res.x[-1] == 0.0
    assert spring.info["compressed"] == ["behind"]


def test_min_energy_equals_spring_without_compression():
    mdl = model()
    spring = invstat.solve(mdl, "spring")
    assert np.all(spring.x > 0)
    np.testing.assert_allclose(invstat.solve(mdl, "min_energy").x, spring.x, rtol=1e-7)


def test_min_energy_needs_stiffness():
    mdl = model([vertical_muscle(30.0)])
    with pytest.raises(invstat.ModelFileError,
                       match=r"criterion 'min_energy' needs a stiffness for every muscle"):
        invstat.solve(mdl, "min_energy")


def test_min_joint_reaction_muscle_over_the_bite():
    # a muscle straight above the bite carries it with zero reactions; the other stays idle
    mdl = model([vertical_muscle(60.0), vertical_muscle(30.0)])
    res = invstat.solve(mdl, "min_joint_reaction")
    check(res, mdl, np.array([100.0, 0.0]))
    np.testing.assert_allclose(res.reactions, 0.0, atol=1e-4)  # sqrt of the gap tol
    assert res.fun == pytest.approx(0.0, abs=1e-8)


def test_weighted_force_plus_force_squared():
    # sum F + a sum F^2: F_i = max(0, (lam m_i - 1) / (2 a)), lam from sum m F = M
    mdl, m, M, *_ = setup([*MUSCLES, NEG])
    a = 0.01

    def forces(lam):
        return np.maximum(0.0, (lam * m - 1) / (2 * a))

    lo, hi = 0.0, 10.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if m @ forces(mid) < M else (lo, mid)
    expected = forces(0.5 * (lo + hi))
    res = invstat.solve(mdl, "weighted",
                        options={"terms": {"min_force": 1.0, "min_force_squared": a}})
    check(res, mdl, expected)
    assert res.fun == pytest.approx(expected.sum() + a * np.sum(expected ** 2), rel=1e-7)


def test_weighted_single_term_is_that_criterion():
    mdl = model()
    a = invstat.solve(mdl, "weighted", options={"terms": {"polynomial": 5.0},
                                                "term_options": {"polynomial": {"p": 3}}})
    b = invstat.solve(mdl, "polynomial", options={"p": 3})
    np.testing.assert_allclose(a.x, b.x, rtol=1e-7)
    assert a.fun == pytest.approx(5 * b.fun, rel=1e-7)


def test_weighted_rejects_bad_terms():
    with pytest.raises(invstat.UnknownCriterionError, match="unknown criterion 'nope'"):
        invstat.solve(model(), "weighted", options={"terms": {"nope": 1.0}})
    with pytest.raises(invstat.OptionError, match="not an optimisation criterion"):
        invstat.solve(model(), "weighted", options={"terms": {"spring": 1.0}})
    with pytest.raises(invstat.OptionError, match="set upper_bounds on 'weighted' itself"):
        invstat.solve(model(), "weighted", options={
            "terms": {"min_force": 1.0}, "term_options": {"min_force": {"upper_bounds": True}}})


def test_upper_bounds_move_load_to_other_muscles():
    # min_force with a capacity on the best muscle: it saturates, the next best takes the rest
    mdl, m, M, _, fmax, _ = setup()
    order = np.argsort(m)[::-1]
    best, second = order[0], order[1]
    assert m[best] * fmax[best] < M  # the best muscle alone cannot carry the bite
    expected = np.zeros(len(m))
    expected[best] = fmax[best]
    expected[second] = (M - m[best] * fmax[best]) / m[second]
    assert expected[second] <= fmax[second]
    res = invstat.solve(mdl, "min_force", options={"upper_bounds": True})
    check(res, mdl, expected)


def test_min_force_tie_is_flagged_and_split_by_minimum_norm():
    mdl = model([vertical_muscle(40.0, x=10.0), vertical_muscle(40.0, x=-10.0),
                 vertical_muscle(20.0)])
    res = invstat.solve(mdl, "min_force")
    check(res, mdl, np.array([75.0, 75.0, 0.0]))
    assert res.nonunique
    assert "not unique in the muscle forces (free: m0, m1)" in res.message
    assert "minimum-norm" in res.message
    np.testing.assert_allclose(res.tie_break.force_ranges["m0"], [0.0, 150.0], atol=1e-5)
    np.testing.assert_allclose(res.tie_break.force_ranges["m2"], [0.0, 0.0], atol=1e-5)
    assert res.to_dict()["nonunique"] is True
    # tie_break="none" keeps the first-stage answer, still an optimum
    raw = invstat.solve(mdl, "min_force", options={"tie_break": "none"})
    assert raw.fun == pytest.approx(150.0, rel=1e-8) and not raw.nonunique


def test_min_joint_reaction_identical_muscles_nonunique():
    twin = vertical_muscle(60.0)
    mdl = model([twin, dict(twin), vertical_muscle(30.0)])
    res = invstat.solve(mdl, "min_joint_reaction")
    check(res, mdl, np.array([50.0, 50.0, 0.0]))
    assert res.nonunique and "free: m0, m1" in res.message


def test_backend_choice_and_capability_error():
    mdl = model()
    a = invstat.solve(mdl, "min_force_squared", options={"backend": "clarabel"})
    b = invstat.solve(mdl, "min_force_squared", options={"backend": "ipopt"})
    c = invstat.solve(mdl, "min_force_squared")  # auto: the compiled solver
    assert (a.solver, b.solver, c.solver) == ("clarabel", "ipopt", "dual_newton")
    np.testing.assert_allclose(a.x, b.x, rtol=1e-7)
    np.testing.assert_allclose(c.x, b.x, rtol=1e-7)
    with pytest.raises(invstat.OptionError,
                       match=r"smooth non-quadratic objective, which the clarabel backend "
                             r"cannot take .*use backend='ipopt'"):
        invstat.solve(mdl, "min_stress_cubed", options={"backend": "clarabel"})
    with pytest.raises(invstat.OptionError, match="option 'backend' must be"):
        invstat.solve(mdl, "min_force", options={"backend": "gurobi"})


def test_result_diagnostics():
    res = invstat.solve(model(), "min_force_squared", options={"backend": "clarabel"})
    assert res.solver == "clarabel" and res.nit > 0 and res.solve_time > 0
    assert res.kkt_residual < 1e-8
    assert res.info["objective_class"] == "quadratic"
    assert res.info["reactions_eliminated"] is True
    assert res.fun == pytest.approx(np.sum(res.x ** 2), rel=1e-12)


def test_formulation_is_symbolic_in_p():
    # one formulation serves every parameter vector: change the bite, forces scale
    mdl = model()
    eq = invstat.equilibrium(mdl)
    crit = invstat.make_criterion("min_force_squared")
    form = crit.formulate(eq)
    assert form.p is eq.p and form.eliminated and form.objective_class == "quadratic"
    f1 = crit.solve(eq, eq.p0).x
    f2 = crit.solve(eq, eq.parameter_vector(params={"loads.bite.magnitude": 250.0})).x
    np.testing.assert_allclose(f2, 2.5 * f1, rtol=1e-7)
    cp = invstat.compile_problem(crit, eq)  # built once (from a formulation), cached
    assert invstat.compile_problem(crit, eq) is cp and cp.form.objective_class == "quadratic"


@pytest.mark.parametrize("seed", [None, 11, 12, 13])
def test_min_energy_equals_spring_on_the_bundled_model(seed):
    from problems import perturbed_params

    model = invstat.load_model("default")
    params = perturbed_params(model, seed, mm=3.0) if seed is not None else None
    spring = invstat.solve(model, "spring", params=params)
    energy = invstat.solve(model, "min_energy", params=params)
    assert energy.status == "optimal"
    if not spring.info["compressed"]:
        np.testing.assert_allclose(energy.x, spring.x, rtol=1e-6, atol=1e-6 * spring.x.max())
    else:  # pragma: no cover - the perturbations above compress nothing
        assert np.all(energy.x >= 0)


def test_min_energy_reproduces_table1():
    from problems import TABLE1

    res = invstat.solve("default", "min_energy")
    for muscle, (work, bal) in TABLE1.items():
        assert res.muscle_forces[f"{muscle}_right"] == pytest.approx(work, abs=0.051)
        assert res.muscle_forces[f"{muscle}_left"] == pytest.approx(bal, abs=0.051)


OPTIONS = [{}, {"upper_bounds": True}, {"friction": 0.4}, {"unilateral": True},
           {"upper_bounds": True, "friction": {"condyle_right": 0.3}}]


@pytest.mark.parametrize("options", OPTIONS, ids=lambda o: ",".join(o) or "plain")
@pytest.mark.parametrize("name", ["min_force", "min_force_squared", "min_stress_cubed",
                                  "polynomial", "min_max_activation", "min_energy",
                                  "min_joint_reaction", "weighted"])
def test_every_optimum_balances_the_load(name, options):
    # the bundled supports get one inferior-pointing direction so that unilateral=true is
    # meaningful (the fossa pushes the condyle down)
    data = invstat.load_model("default").to_dict()
    for s in data["supports"].values():
        s["directions"] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]
    mdl = invstat.model_from_dict(data)
    res = invstat.solve(mdl, name, options=options)
    assert res.status == "optimal", res.message
    assert res.residual <= 1e-8
    assert equilibrium_defect(res, mdl) <= 1e-8
    assert np.all(res.x >= 0)
    if options.get("upper_bounds"):
        fmax = np.array([m.fmax for m in mdl.muscles.values()])
        assert np.all(res.x <= fmax * (1 + 1e-8))
    if options.get("unilateral"):
        assert np.all(res.reactions[:, 2] <= 1e-7)  # pushes down only


def test_compiled_backends_reuse():
    # Clarabel: one native solver, data updated for a new load; Ipopt: warm start
    mdl = model()
    eq = invstat.equilibrium(mdl)
    p2 = eq.parameter_vector(params={"loads.bite.magnitude": 170.0})
    crit = invstat.make_criterion("min_force_squared")
    prob = crit.compiled(eq)
    solver, data = prob.solver(eq.p0)
    first = prob.resolve(solver, data)
    _, q, _, b, _ = prob.data(p2)
    again = prob.resolve(solver, data, q=q, b=b)
    np.testing.assert_allclose(again.x, prob.solve(p2).x, rtol=1e-8)
    np.testing.assert_allclose(again.x, 1.7 * first.x, rtol=1e-8)
    # a new geometry (P, A change too) through the same native solver
    p3 = eq.parameter_vector(params={"muscles.a.insertion.y": 35.0})
    np.testing.assert_allclose(prob.resolve(solver, data, p=p3).x, prob.solve(p3).x, rtol=1e-8)
    cubed = invstat.make_criterion("min_stress_cubed").compiled(eq)
    cold = cubed.solve(eq.p0)
    warm = cubed.solve(p2, warm_start=True)
    np.testing.assert_allclose(warm.x, 1.7 * cold.x, rtol=1e-8)
    assert warm.nit <= cold.nit


def test_status_maps_cover_the_native_vocabularies():
    import clarabel

    from invstat.problem.backends import CLARABEL_STATUS, IPOPT_STATUS

    natives = [k for k in vars(clarabel.SolverStatus) if k[0].isupper()]
    assert natives and set(natives) <= set(CLARABEL_STATUS)
    assert set(CLARABEL_STATUS.values()) <= set(invstat.STATUSES)
    assert set(IPOPT_STATUS.values()) <= set(invstat.STATUSES)


def test_unbounded_plugin_is_a_solver_error_without_forces():
    import casadi as ca

    class MaxForce(invstat.OptimisationCriterion):
        name = "test_max_force"
        description = "maximise the total force (unbounded without upper bounds)"

        def objective(self, b):
            return -ca.sum1(b.F)

    mdl = model([*MUSCLES, NEG])  # the muscle behind the hinge lets the others grow without end
    res = invstat.solve(mdl, MaxForce())
    assert res.status == "solver_error" and np.all(np.isnan(res.x))
    assert "DualInfeasible" in res.message and "unbounded" in res.message
    # with the upper bounds it is a bounded LP
    bounded = invstat.solve(mdl, MaxForce(upper_bounds=True))
    assert bounded.status == "optimal"
    assert bounded.fun == pytest.approx(-np.sum(bounded.x), rel=1e-9)


def test_plugin_objective_errors_are_clear():
    import casadi as ca

    class Vector(invstat.OptimisationCriterion):
        name = "test_vector"

        def objective(self, b):
            return b.F

    class Stray(invstat.OptimisationCriterion):
        name = "test_stray"

        def objective(self, b):
            return ca.sum1(b.F) + ca.SX.sym("stray")

    with pytest.raises(TypeError, match=r"must return a scalar.*casadi.sum1"):
        invstat.solve(model(), Vector())
    with pytest.raises(TypeError, match=r"symbols that are not decision variables.*stray"):
        invstat.solve(model(), Stray())


@pytest.mark.parametrize("name", ["min_force", "min_force_squared", "min_stress_cubed",
                                  "min_max_activation", "min_energy", "min_joint_reaction"])
def test_mirror_image_swaps_the_sides(name):
    # the tie-break is deterministic and has no side preference: the mirrored model (bite on
    # the left) gives the mirrored forces
    from problems import mirror_model, swap_side

    model = invstat.load_model("default")
    a = invstat.solve(model, name)
    b = invstat.solve(mirror_model(model), name)
    fb = b.muscle_forces
    swapped = np.array([fb[swap_side(m)] for m in a.muscle_names])
    np.testing.assert_allclose(swapped, a.x, rtol=1e-6, atol=1e-6 * a.x.max())
    assert a.nonunique == b.nonunique
    np.testing.assert_array_equal(invstat.solve(model, name).x, a.x)  # deterministic


def test_formulation_views():
    eq = invstat.equilibrium(model())
    form = invstat.make_criterion("min_max_activation", upper_bounds=True,
                                  friction=0.5).formulate(eq)
    n, m = eq.n_muscles, eq.n_reactions
    assert form.nx == n + m + 1 and form.variable_names[-1] == "t"
    assert form.equalities.numel() == 6  # full equilibrium: the cones need the reactions
    assert form.inequalities.numel() == 3 * n  # tension, upper bounds, epigraph
    assert len(form.cones) == 2 and all(c.numel() == 3 for c in form.cones)
    x = np.arange(form.nx, dtype=float)
    np.testing.assert_array_equal(form.forces(x), np.arange(n))
    np.testing.assert_array_equal(form.reactions(x), np.arange(n, n + m))
    assert form.groups == ("equilibrium", "tension", "upper_bounds", "friction", "epigraph")


def test_compiled_ipopt_problem_is_differentiable_in_p():
    # the interface the sensitivity work builds on: nlpsol of the eliminated formulation,
    # symbolic in p, differentiated by casadi, against central finite differences
    import casadi as ca

    from invstat.problem.backends import IpoptBackend

    mdl = model([*MUSCLES, NEG])
    eq = invstat.equilibrium(mdl)
    form = invstat.make_criterion("min_stress_cubed").formulate(eq)
    prob = IpoptBackend().compile(form, clip_inactive_lam=True)
    p = ca.MX.sym("p", eq.p.numel())
    lbx, ubx = prob.bounds(eq.p0)
    sol = prob.nlp(x0=np.ones(form.nx), p=p, lbx=lbx, ubx=ubx, lbg=prob.lbg, ubg=prob.ubg)
    idx = [eq.index("muscles.a.insertion.y"), eq.index("loads.bite.point.y")]
    J = np.asarray(ca.Function("J", [p], [ca.jacobian(sol["x"], p)])(eq.p0))[:, idx]
    h = 1e-5
    for k, i in enumerate(idx):
        e = np.zeros(eq.p.numel())
        e[i] = h
        fd = (prob.solve(eq.p0 + e).x - prob.solve(eq.p0 - e).x) / (2 * h)
        np.testing.assert_allclose(J[:, k], fd, atol=1e-6 * max(1.0, np.abs(fd).max()))
    assert np.abs(J).max() > 0.1
