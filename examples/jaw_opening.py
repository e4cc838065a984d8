"""Jaw opening: forces, condylar loads and bite-force capacity of the 24-muscle jaw against gape.

Run: python examples/jaw_opening.py  (docs/jaw-positions.md explains every number)
"""

from __future__ import annotations

import invstat
from invstat.statics.pose import on_eminence

model = invstat.load_model("dynjaw24")
eminence = on_eminence(model)  # the condyles glide on the articular eminence

print("gape  open  glide  capacity (balls)  capacity (eminence)  force-length (balls)")
for gape in (0.0, 10.0, 20.0, 30.0):
    pose = {"gape": gape}
    balls = invstat.capacity(model, "incisal", pose=pose)
    glide = invstat.capacity(eminence, "incisal", pose=pose)
    scaled = invstat.capacity(model, "incisal", pose=pose, force_length=True)
    T = invstat.equilibrium(model).pose_transform(
        invstat.equilibrium(model).parameter_vector(pose=pose))
    print(f"{gape:4.0f} {T['open_deg']:5.1f} {T['glide_mm']:6.1f} {balls.magnitude:12.1f} N "
          f"{glide.magnitude:16.1f} N {scaled.magnitude:17.1f} N")

# the 439 N molar bite of the paper at 20 mm gape, after a 5 mm advancement
res = invstat.solve(model, "min_max_activation", plan={"dtr": 5.0}, pose={"gape": 20.0})
print(f"\n{res.status}: largest activation {res.fun:.3f}; condylar reactions (N):")
for name, r in res.support_reactions.items():
    print(f"  {name}: {[round(v, 1) for v in r]}")

# how the forces change as the mouth opens (exact derivatives, N per mm of gape)
s = invstat.sensitivity(model, "spring", params=["gape"], pose={"gape": 20.0})
for name, d in zip(s.muscle_names, s.jacobian[:, 0], strict=True):
    if abs(d) > 1.0:
        print(f"  d F[{name}] / d gape = {d:+.2f} N/mm")
