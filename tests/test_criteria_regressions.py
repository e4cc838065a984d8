"""Regression examples found by tests/test_properties.py in the optimisation criteria.

Each model is a rounded copy of a hypothesis example that failed before the fix named in the
test; they run in well under a second.
"""

from __future__ import annotations

import numpy as np
import pytest

import invstat
from invstat import tolerances as tol

#: min_energy: Clarabel 0.11 stalled at MaxIterations (status iteration_limit) on this
#: three-muscle hinge under 728 N; fixed by the rescaled retry in ClarabelProblem.solve.
STALLED_QP = {'name': 'stalled',
 'frame': {'anterior': [0.0, 1.0, 0.0], 'superior': [0.0, 0.0, 1.0]},
 'segments': {'body': {}},
 'supports': {'joint_a': {'segment': 'body', 'point': [55.8296, 0.5563, 0.8422]},
              'joint_b': {'segment': 'body', 'point': [-55.8296, 0.5563, 0.8422]}},
 'muscles': {'m0': {'segment': 'body',
                    'insertion': [0.0, 10.265, -2.1589],
                    'origin': [13.9363, -1.3706, 43.8432],
                    'pcsa': 2.4448,
                    'stiffness': 6.2752,
                    'max_stress': 40.0},
             'm1': {'segment': 'body',
                    'insertion': [17.6413, 19.1016, 2.792],
                    'origin': [28.1703, 4.8406, 82.4591],
                    'pcsa': 5.3802,
                    'stiffness': 24.1921,
                    'max_stress': 40.0},
             'm2': {'segment': 'body',
                    'insertion': [0.0, 46.1309, -8.459],
                    'origin': [-1.0, 50.5436, 49.1366],
                    'pcsa': 2.9342,
                    'stiffness': 5.7687,
                    'max_stress': 40.0}},
 'loads': {'bite': {'segment': 'body',
                    'point': [20.124, 54.3961, 7.1212],
                    'direction': [0.0, -0.0001, -1.0],
                    'magnitude': 727.6588}}}

#: weighted (min_force + 0.01 min_joint_reaction): the tie-break stage replaced an exact first
#: stage by one with equilibrium residual 1.3e-7 (optimal_inaccurate) although the optimum is
#: unique; fixed in optimise.solve_formulation (keep the first stage then).
TIE_BREAK = {'name': 'tie-break',
 'frame': {'anterior': [-0.957612, -0.059713, -0.281806],
           'superior': [0.046405, 0.933524, -0.3555]},
 'segments': {'body': {}},
 'supports': {'joint_a': {'segment': 'body',
                          'point': [-18.359731, -6.518512, -77.739318],
                          'directions': [[0.2843, -0.353508, -0.891182],
                                         [-0.957612, -0.059713, -0.281806],
                                         [0.046405, 0.933524, -0.3555]]},
              'joint_b': {'segment': 'body',
                          'point': [-50.873983, 33.910789, 24.181563],
                          'directions': [[0.2843, -0.353508, -0.891182],
                                         [-0.957612, -0.059713, -0.281806],
                                         [0.046405, 0.933524, -0.3555]]}},
 'muscles': {'m0': {'segment': 'body',
                    'insertion': [-32.794474, 3.840658, -52.420944],
                    'origin': [-22.89194, 73.743463, -76.990473],
                    'pcsa': 3.272818,
                    'stiffness': 11.273182,
                    'max_stress': 40.0},
             'm1': {'segment': 'body',
                    'insertion': [-72.756943, 6.400292, -57.088292],
                    'origin': [-67.575012, 57.286509, -85.479691],
                    'pcsa': 2.993091,
                    'stiffness': 11.0,
                    'max_stress': 40.0},
             'm2': {'segment': 'body',
                    'insertion': [-52.514904, 3.846914, -37.499019],
                    'origin': [-32.038179, 54.770546, -53.150925],
                    'pcsa': 2.550207,
                    'stiffness': 15.16617,
                    'max_stress': 40.0},
             'm3': {'segment': 'body',
                    'insertion': [-59.263057, 11.228662, -33.662593],
                    'origin': [-50.800144, 55.323553, -65.285648],
                    'pcsa': 3.780454,
                    'stiffness': 23.167066,
                    'max_stress': 40.0},
             'm4': {'segment': 'body',
                    'insertion': [-75.915128, -2.392799, -33.571576],
                    'origin': [-71.745504, 51.122972, -59.080213],
                    'pcsa': 5.938019,
                    'stiffness': 15.740865,
                    'max_stress': 40.0},
             'm5': {'segment': 'body',
                    'insertion': [-46.130038, -3.727406, -74.035029],
                    'origin': [-42.417615, 70.954482, -102.475028],
                    'pcsa': 3.506795,
                    'stiffness': 18.028022,
                    'max_stress': 40.0}},
 'loads': {'bite': {'segment': 'body',
                    'point': [-61.503758, 2.737102, -59.066397],
                    'direction': [-0.293341, -0.976076, 0.211526],
                    'magnitude': 240.961944}}}


def test_min_energy_does_not_stall():
    model = invstat.model_from_dict(STALLED_QP)
    res = invstat.solve(model, "min_energy")
    assert res.status == "optimal", res.message
    assert res.residual < tol.EQUILIBRIUM_RTOL
    # no spring is compressed here, so min_energy equals the spring answer
    spring = invstat.solve(model, "spring")
    assert spring.x.min() > 0
    np.testing.assert_allclose(res.x, spring.x, rtol=1e-6)
    assert res.x == pytest.approx([97.699, 834.46, 497.85], rel=1e-4)


@pytest.mark.parametrize("backend", ["clarabel", "ipopt"])
def test_min_energy_backends_agree(backend):
    model = invstat.model_from_dict(STALLED_QP)
    res = invstat.solve(model, "min_energy", options={"backend": backend})
    assert res.status == "optimal", res.message
    np.testing.assert_allclose(res.x, invstat.solve(model, "spring").x, rtol=1e-6)


def test_weighted_unique_optimum_keeps_its_accuracy():
    res = invstat.solve(invstat.model_from_dict(TIE_BREAK), "weighted")
    assert res.status == "optimal", res.message
    assert res.residual < tol.EQUILIBRIUM_RTOL
    assert not res.nonunique
    assert res.x.min() >= 0


def _vertical(y):
    return {"segment": "body", "insertion": [0.0, y, 0.0], "origin": [0.0, y, 40.0],
            "pcsa": 1.0, "stiffness": 2.0}


#: weighted returned F_m1 = -1.8e-8 N (a push, at the solver's feasibility tolerance) on this
#: three-muscle hinge under 10 N; fixed in optimise.solve_formulation: tension-only forces are
#: clipped at zero (and the clipped forces' equilibrium is still checked).
SMALL_PUSH = {"name": "small push", "frame": {"anterior": [0.0, 1.0, 0.0],
                                              "superior": [0.0, 0.0, 1.0]},
              "segments": {"body": {}},
              "supports": {"joint_a": {"segment": "body", "point": [40.0, 0.0, 0.0]},
                           "joint_b": {"segment": "body", "point": [-40.0, 0.0, 0.0]}},
              "muscles": {"m0": _vertical(22.0), "m1": _vertical(5.0), "m2": _vertical(23.0)},
              "loads": {"bite": {"segment": "body", "point": [0.0, 40.0, 0.0],
                                 "direction": [0.0, 0.0, -1.0], "magnitude": 10.0}}}


@pytest.mark.parametrize("name", [c for c in invstat.available_criteria() if c != "spring"])
def test_tension_only_forces_are_never_negative(name):
    res = invstat.solve(invstat.model_from_dict(SMALL_PUSH), name)
    assert res.status == "optimal", res.message
    assert res.x.min() >= 0.0
    assert res.residual < tol.EQUILIBRIUM_RTOL


# -- zero moment arms (hypothesis, long profile) ---------------------------------------------
def _hinge(sup, muscles, point, direction, magnitude):
    return {"name": "finding", "frame": {"anterior": [0.0, 1.0, 0.0], "superior": [0.0, 0.0, 1.0]},
            "segments": {"body": {}},
            "supports": {"joint_a": {"segment": "body", "point": list(sup)},
                         "joint_b": {"segment": "body", "point": [-sup[0], sup[1], sup[2]]}},
            "muscles": {f"m{i}": {"segment": "body", "insertion": ins, "origin": org,
                                  "pcsa": 1.0, "stiffness": 2.0}
                        for i, (ins, org) in enumerate(muscles)},
            "loads": {"bite": {"segment": "body", "point": point, "direction": direction,
                               "magnitude": magnitude}}}


#: hypothesis (long profile): m1's line meets the hinge axis (zero moment arm)
ZERO_ARM_JR = _hinge([43.0, 2.0, 0.0], [([0.0, 25.0, 0.0], [1.0, 25.0, 46.0]),
                                        ([1.0, 5.0, 0.0], [1.0, 5.0, 40.0]),
                                        ([0.0, 24.0, 0.0], [0.0, 24.0, 40.0])],
                     [0.0, 40.0, 0.0], [0.0, 0.0, -1.0], 10.0)
#: hypothesis (long profile): m4's line meets the hinge axis; the cubic objective is flat at 0
ZERO_ARM_SC = _hinge([40.0, 4.999999999999999, 2.0], [([0.0, 8.0, -5.0], [2.0, 12.0, 47.859375]),
                                        ([0.0, 16.25, 0.0], [0.0, 16.25, 40.0]),
                                        ([0.0, 6.75, 0.0], [0.0, 6.75, 40.0]),
                                        ([0.0, 6.0, 3.78125], [1.0, 13.78125, 74.96875]),
                                        ([0.0, 5.0, 0.0], [0.0, 5.0, 40.0])],
                     [0.0, 50.5, 0.0], [0.18307305417933917, 0.0, -1.0], 14.0)


def test_min_joint_reaction_zero_arm_muscle_reaches_tolerance():
    """Was optimal_inaccurate (residual 1.02e-8): the Hessian-only uniqueness test sent this
    unique optimum (the objective has no force term, but the equilibrium pins F) to the
    minimum-norm second stage, whose thin relaxed face Clarabel solved only to AlmostSolved.
    Fixed by the reduced uniqueness test (optimise._maybe_nonunique: null([J_eq; P]))."""
    res = invstat.solve(invstat.model_from_dict(ZERO_ARM_JR), "min_joint_reaction")
    assert res.status == "optimal", (res.status, res.residual)
    assert res.residual < tol.EQUILIBRIUM_RTOL
    assert not res.nonunique and res.tie_break is None
    assert res.x.min() >= 0.0
    # m0 alone carries the load (m1, m2 idle); the same optimum from Ipopt
    ip = invstat.solve(invstat.model_from_dict(ZERO_ARM_JR), "min_joint_reaction",
                       options={"backend": "ipopt"})
    np.testing.assert_allclose(res.x, ip.x, atol=1e-6)
    assert res.x == pytest.approx([16.525642, 0.0, 0.0], abs=1e-6)
    assert res.fun == pytest.approx(ip.fun, rel=1e-9)


def test_min_stress_cubed_zero_arm_muscle_converges():
    """Was optimal_inaccurate: Ipopt stopped at Solved_To_Acceptable_Level with the idle
    zero-arm muscle at 4.4e-5 N (a degenerate bound: (F/A)^3 has zero slope and curvature at 0).
    Fixed by the active-set polish (optimise._polish), which verifies the KKT conditions."""
    model = invstat.model_from_dict(ZERO_ARM_SC)
    res = invstat.solve(model, "min_stress_cubed")
    assert res.status == "optimal", (res.status, res.info.get("native_status"))
    assert res.residual < tol.EQUILIBRIUM_RTOL
    assert res.x.min() >= 0.0
    # known answer on a hinge with free reactions (all PCSA 1): F_i = h sqrt(G_i) / sum G_j^1.5
    eq = invstat.equilibrium(model)
    num = eq.numeric(eq.p0)
    G, h = np.asarray(num.G, float).ravel(), float(np.asarray(num.h).ravel()[0])
    assert abs(G[4]) < 1e-12 and G[:4].min() > 0  # m4: zero moment arm
    Gp = np.where(np.abs(G) < 1e-12, 0.0, G)  # G[4] is rounding noise (~1e-17)
    np.testing.assert_allclose(res.x, h * np.sqrt(Gp) / np.sum(Gp ** 1.5), rtol=1e-10,
                               atol=1e-12)
    assert res.x[4] == 0.0
    assert res.kkt_residual < tol.POLISH_KKT_RTOL


#: hypothesis (long profile): weighted (min_force + min_joint_reaction) on six muscles: the
#: equilibrium pins F but the Hessian alone did not show it, so the second stage ran and its
#: equilibrium residual was 1.46e-8 (optimal_inaccurate); fixed by the reduced uniqueness test.
WEIGHTED_UNIQUE = {'name': 'weighted unique',
 'frame': {'anterior': [0.0, 1.0, 0.0], 'superior': [0.0, 0.0, 1.0]},
 'segments': {'body': {}},
 'supports': {'joint_a': {'segment': 'body', 'point': [51.0, -1.8820678062829383, 0.8]},
              'joint_b': {'segment': 'body', 'point': [-51.0, -1.8820678062829383, 0.8]}},
 'muscles': {'m0': {'segment': 'body',
                    'insertion': [0.0, 41.0, 7.5],
                    'origin': [0.0, 26.5, 82.0],
                    'pcsa': 1.0,
                    'stiffness': 2.0,
                    'max_stress': 40.0},
             'm1': {'segment': 'body',
                    'insertion': [1.25, 5.0, 0.0],
                    'origin': [16.25, 5.0, 40.0],
                    'pcsa': 1.0,
                    'stiffness': 2.0,
                    'max_stress': 40.0},
             'm2': {'segment': 'body',
                    'insertion': [0.0, 7.0, 0.0],
                    'origin': [0.0, 7.0, 40.0],
                    'pcsa': 1.0,
                    'stiffness': 2.0,
                    'max_stress': 40.0},
             'm3': {'segment': 'body',
                    'insertion': [1.0, 36.0, -10.0],
                    'origin': [11.0, 21.0, 41.0],
                    'pcsa': 1.0,
                    'stiffness': 2.0,
                    'max_stress': 40.0},
             'm4': {'segment': 'body',
                    'insertion': [0.0, 34.0, 0.0],
                    'origin': [-1.0, 19.625, 71.0],
                    'pcsa': 1.0,
                    'stiffness': 2.0,
                    'max_stress': 40.0},
             'm5': {'segment': 'body',
                    'insertion': [0.0, 38.734375, -9.0625],
                    'origin': [0.0, 25.453125, 57.4375],
                    'pcsa': 1.0,
                    'stiffness': 2.0,
                    'max_stress': 40.0}},
 'loads': {'bite': {'segment': 'body',
                    'point': [1.0, 43.6875, 0.0],
                    'direction': [0.0, 0.0, -1.0],
                    'magnitude': 385.5}}}


def test_weighted_unique_optimum_skips_the_second_stage():
    res = invstat.solve(invstat.model_from_dict(WEIGHTED_UNIQUE), "weighted")
    assert res.status == "optimal", (res.status, res.residual)
    assert res.residual < tol.EQUILIBRIUM_RTOL
    assert not res.nonunique and res.tie_break is None
    assert res.x.min() >= 0.0
    ip = invstat.solve(invstat.model_from_dict(WEIGHTED_UNIQUE), "weighted",
                       options={"backend": "ipopt"})
    assert res.fun == pytest.approx(ip.fun, rel=1e-8)


@pytest.mark.parametrize("arm", [0.2, 0.1, 0.05])
def test_min_max_activation_small_arm_is_unique(arm):
    """Was flagged non-unique (at 0.05 mm) with forces up to 1.1e-6 relative from the exact
    answer: the tie-break ran over a face relaxed by FACE_RTOL, along which the small-arm
    muscle's force could move by eps / arm, and returned the low end of that spurious range.
    Every muscle with a positive arm sits at the common activation with a positive multiplier
    (strict complementarity), so the uniqueness test (strongly active rows) proves the optimum
    unique and no tie-break stage runs. Known answer: F_i = t Fmax_i, t = M / sum m_i Fmax_i."""
    from problems import hinge_dict, vertical_muscle

    arms = np.array([30.0, 20.0, 10.0, arm])
    model = invstat.model_from_dict(hinge_dict(
        [vertical_muscle(a, x=5.0 * i, pcsa=1.0 + 0.3 * i) for i, a in enumerate(arms)]))
    res = invstat.solve(model, "min_max_activation")
    assert res.status == "optimal" and not res.nonunique and res.tie_break is None
    fmax = np.array([m.fmax for m in model.muscles.values()])
    t = 100.0 * 60.0 / np.sum(arms * fmax)
    np.testing.assert_allclose(res.x, t * fmax, rtol=1e-8, atol=1e-8 * np.max(res.x))
