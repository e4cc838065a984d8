"""Quickstart: load the bundled model, solve the paper's spring model, check the small-rotation
assumption, and calibrate stiffnesses yourself.

Run: python examples/quickstart.py
"""

import invstat

model = invstat.load_model("default")  # pachnicz2021: dynjaw geometry, calibrated springs
res = invstat.solve(model, "spring")
print(f"status {res.status}, equilibrium residual {res.residual:.1e}")
for name, force in res.muscle_forces.items():
    print(f"  {name:28s} {force:8.2f} N")
print("condyle reactions (N):", {k: [round(v, 1) for v in r]
                                 for k, r in res.support_reactions.items()})
print(f"hinge opening of the linear model: {res.info['hinge_opening_deg']:.1f} deg")

# the 'small' displacement is ~21 deg: compare with the exact finite rotation
finite = invstat.solve(model, "spring", options={"finite": True})
print(f"finite rotation {finite.info['finite_rotation_deg']:.1f} deg; largest force change "
      f"{100 * finite.info['max_relative_difference_from_linear']:.1f}%")

# Steps I-II of the paper on the uncalibrated geometry
cal = invstat.calibrate("dynjaw", "table1", reference_stiffness=11.0)
print(f"Step I bite force {cal.bite_force:.1f} N")
for row in cal.table():
    print(f"  {row['muscle']:22s} working {row['working_N_per_mm']:6.2f}  "
          f"balancing {row['balancing_N_per_mm']:6.2f} N/mm")
