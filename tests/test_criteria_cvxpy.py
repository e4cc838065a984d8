"""Every convex criterion solved a second, independent way: written directly in cvxpy.

The cvxpy problems use only the numeric statics (``eq.numeric(p)``: A_F, A_R, w, PCSA, Fmax,
stiffness) and are solved with Clarabel through cvxpy; (F/A)^3 and (F/Fmax)^p are written with
explicit 3-D power cones. Agreement to 1e-6 relative on the bundled models and on randomly
perturbed ones; every returned optimum balances the load to 1e-8.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np
import pytest
from problems import equilibrium_defect, perturbed_params

import invstat

TIGHT = {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11, "max_iter": 500}
# power cones need a tighter gap: the argmin of a flat objective is only as good as sqrt(gap)
POWER = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "max_iter": 500}


def cvx(name, s, model, *, p=2.0, upper=False, unilateral=False, friction=None,
        terms=None):
    """The criterion in cvxpy: returns (F, objective value); min-norm tie-break where needed."""
    n, m = s.A_F.shape[1], s.A_R.shape[1]
    F = cp.Variable(n)
    r = cp.Variable(m)
    cons = [F >= 0, s.A_F @ F + s.A_R @ r + s.w == 0]
    if upper:
        cons.append(F <= s.fmax)
    if unilateral:
        cons.append(r >= 0)
    # reaction vector of each support (zero plan: the model's own directions)
    cols = {}
    j = 0
    for sname, sup in model.supports.items():
        D = np.array(sup.directions, float).T  # (3, n_dir)
        cols[sname] = D @ r[j:j + D.shape[1]]
        j += D.shape[1]
    if friction:
        for sname, mu in friction.items():
            R = cols[sname]
            nrm = -np.asarray(model.frame.superior, float)
            Rt = R - (nrm @ R) * nrm
            cons.append(cp.norm(Rt, 2) <= mu * (nrm @ R))

    def objective(kind, pw=p):
        if kind == "min_force":
            return cp.sum(F)
        if kind == "min_force_squared":
            return cp.sum_squares(F)
        if kind == "min_energy":
            return cp.sum(cp.multiply(1 / (2 * s.stiffness), cp.square(F)))
        if kind == "min_joint_reaction":
            return sum(cp.sum_squares(R) for R in cols.values())
        if kind == "min_max_activation":
            return cp.max(cp.multiply(1 / s.fmax, F))
        if kind == "polynomial" and pw == 2:
            return cp.sum_squares(cp.multiply(1 / s.fmax, F))
        if kind in ("min_stress_cubed", "polynomial"):
            scale, power = (s.pcsa, 3.0) if kind == "min_stress_cubed" else (s.fmax, pw)
            t = cp.Variable(n)
            # (t_i, 1, F_i/scale_i) in the power cone K_{1/power}: t^(1/power) >= |F/scale|
            cons.append(cp.PowCone3D(t, np.ones(n), cp.multiply(1 / scale, F), 1 / power))
            return cp.sum(t)
        raise AssertionError(kind)

    if terms:
        obj = sum(w * objective(k) for k, w in terms.items())
    else:
        obj = objective(name)
    prob = cp.Problem(cp.Minimize(obj), cons)
    if any(isinstance(c, cp.PowCone3D) for c in cons):
        for gap in (1e-12, 3e-12, 1e-11):  # the tightest gap Clarabel reaches as "optimal"
            with warnings.catch_warnings():  # "may be inaccurate" before the looser retry
                warnings.simplefilter("ignore")
                prob.solve(solver=cp.CLARABEL, **{**POWER, "tol_gap_abs": gap,
                                                  "tol_gap_rel": gap})
            if prob.status == "optimal":
                break
    else:
        prob.solve(solver=cp.CLARABEL, **TIGHT)
    assert prob.status == "optimal", prob.status
    return F.value, prob.value, prob, F, cons, obj, cols


def min_norm_stage(prob_parts, fstar, linear):
    """min |F|^2 over the optimal set: objective <= f* for a linear objective; for the
    reaction objectives (strictly convex in the reactions) the reactions fixed at R* too."""
    _, _, _, F, cons, obj, cols = prob_parts
    extra = [cp.sum(F) <= cp.sum(F.value) + 1e-9 * (1 + abs(float(np.sum(F.value))))]
    if linear:
        extra = [obj <= fstar + 1e-9 * (1 + abs(fstar))]
    else:
        extra += [cp.abs(R - R.value) <= 1e-7 for R in cols.values()]
    stage = cp.Problem(cp.Minimize(cp.sum_squares(F)), [*cons, *extra])
    stage.solve(solver=cp.CLARABEL, **TIGHT)
    assert stage.status == "optimal"
    return F.value


CONVEX = ["min_force", "min_force_squared", "min_stress_cubed", "polynomial",
          "min_max_activation", "min_energy", "min_joint_reaction"]


def compare(name, model, params=None, options=None, **cvx_kw):
    eq = invstat.equilibrium(model)
    p = eq.parameter_vector(None, params)
    res = invstat.solve(model, name, params=params, options=options)
    assert res.status == "optimal", res.message
    assert res.residual <= 1e-8
    assert equilibrium_defect(res, model.with_parameters(params) if params else model) <= 1e-8
    parts = cvx(name, eq.numeric(p), model, **cvx_kw)
    F, val = parts[0], parts[1]
    scale = max(abs(val), 1e-12)
    assert res.fun == pytest.approx(val, rel=1e-6, abs=1e-9 * scale), (res.fun, val)
    if res.nonunique:
        F = min_norm_stage(parts, val, linear=name == "min_force")
    np.testing.assert_allclose(res.x, F, rtol=1e-6, atol=1e-6 * np.max(np.abs(F)))
    return res


@pytest.mark.parametrize("model_name", ["default", "dynjaw"])
@pytest.mark.parametrize("name", CONVEX)
def test_bundled_models_agree_with_cvxpy(name, model_name):
    model = invstat.load_model(model_name)
    if name == "min_energy" and model_name == "dynjaw":
        pytest.skip("dynjaw has no stiffnesses")
    compare(name, model)


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("name", CONVEX)
def test_perturbed_models_agree_with_cvxpy(name, seed):
    model = invstat.load_model("default")
    compare(name, model, params=perturbed_params(model, seed))


@pytest.mark.parametrize("power", [1.5, 3.0, 4.0])
def test_polynomial_power_cones(power):
    model = invstat.load_model("default")
    compare("polynomial", model, options={"p": power}, p=power)


@pytest.mark.parametrize("name", ["min_force_squared", "min_stress_cubed", "min_max_activation"])
def test_upper_bounds_agree_with_cvxpy(name):
    model = invstat.load_model("default")
    # a heavy bite so that the bounds are active
    params = {"loads.bite_right_first_molar.magnitude": 600.0}  # capacity: about 665 N
    res = compare(name, model, params=params, options={"upper_bounds": True}, upper=True)
    fmax = np.array([m.fmax for m in model.muscles.values()])
    assert np.all(res.x <= fmax * (1 + 1e-9))
    if name != "min_max_activation":
        assert np.any(res.x >= fmax * (1 - 1e-6))  # some bound is active


@pytest.mark.parametrize("name", ["min_force_squared", "min_joint_reaction", "min_stress_cubed"])
def test_friction_cones_agree_with_cvxpy(name):
    # min_stress_cubed: Ipopt with the cone as t >= 0, t^2 >= |v|^2 against power + SOC cones
    model = invstat.load_model("default")
    mu = {"condyle_right": 0.2, "condyle_left": 0.3}
    res = compare(name, model, options={"friction": mu}, friction=mu)
    assert res.info["reactions_eliminated"] is False
    nrm = -np.asarray(model.frame.superior)
    for sname, R in res.support_reactions.items():
        R = np.asarray(R)
        rn = R @ nrm
        assert np.linalg.norm(R - rn * nrm) <= mu[sname] * rn * (1 + 1e-7) + 1e-7


def test_friction_changes_the_forces():
    free = invstat.solve("default", "min_force_squared")
    cone = invstat.solve("default", "min_force_squared", options={"friction": 0.2})
    assert np.max(np.abs(free.x - cone.x)) > 1.0


@pytest.mark.parametrize("seed", [None, 4, 5])
@pytest.mark.parametrize("model_name", ["default", "dynjaw"])
def test_weighted_osborn_baragar_agrees_with_cvxpy(model_name, seed):
    model = invstat.load_model(model_name)
    params = perturbed_params(model, seed) if seed is not None else None
    terms = {"min_force": 1.0, "min_joint_reaction": 0.01}
    compare("weighted", model, params=params, options={"terms": terms}, terms=terms)
    terms = {"min_force_squared": 1.0, "min_max_activation": 1e4}
    compare("weighted", model, params=params, options={"terms": terms}, terms=terms)


def test_unilateral_supports_agree_with_cvxpy():
    # supports pushing along the inferior direction only: a one-direction unilateral condyle
    data = invstat.load_model("default").to_dict()
    for s in data["supports"].values():
        s["directions"] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]
    model = invstat.model_from_dict(data)
    eq = invstat.equilibrium(model)
    s = eq.numeric(eq.p0)
    res = invstat.solve(model, "min_force_squared", options={"unilateral": True})
    # only the z rows are sign-constrained in cvxpy too: r_z >= 0 along -z
    n, m = s.A_F.shape[1], s.A_R.shape[1]
    F, r = cp.Variable(n), cp.Variable(m)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(F)),
                      [F >= 0, s.A_F @ F + s.A_R @ r + s.w == 0, r >= 0])
    prob.solve(solver=cp.CLARABEL, **TIGHT)
    if prob.status == "optimal":
        assert res.status == "optimal"
        np.testing.assert_allclose(res.x, F.value, rtol=1e-6, atol=1e-6 * np.max(F.value))
    else:
        assert res.status == "infeasible"
