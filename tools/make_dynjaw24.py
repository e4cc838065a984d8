"""Regenerate invstat/data/dynjaw24.toml: the 24-muscle ArtiSynth jaw (maintainers only).

Usage: python tools/make_dynjaw24.py [--out FILE]   (from the repository root, with ../shared)

The 12 jaw closers of the bundled ``pachnicz2021`` model (geometry, PCSA and the calibrated
secant stiffnesses) plus the superior and inferior lateral pterygoids, anterior digastrics,
anterior and posterior mylohyoids and geniohyoids of both sides, all from the ArtiSynth dynjaw
model (Hannam et al. 2008; BSD-style licence: keep the notice, cite Hannam et al. 2008).
Numbers are facts from the ArtiSynth files (``derived_muscles_mm.csv`` and the
``l*.landmarkAscii`` landmark sets, cm x 10 -> mm, right side mirrored x -> -x) and from
``JawModel.java`` (maximum forces, tendon ratios, the TMJ plane angle); the source files are
not copied into the project.
"""

from __future__ import annotations

import argparse
import csv
import math
import tomllib
from pathlib import Path

# ../shared beside the repository (or beside a parent folder of it, for a worktree)
SHARED = next((p / "shared" / "data" / "artisynth_dynjaw" for p in Path(__file__).resolve().parents
               if (p / "shared" / "data" / "artisynth_dynjaw").is_dir()),
              Path(__file__).resolve().parents[2] / "shared" / "data" / "artisynth_dynjaw")
DATA = Path("invstat/data")

#: ArtiSynth abbreviation of each muscle (l<abbr>.landmarkAscii).
ABBR = {"superficial_masseter": "sm", "deep_masseter": "dm", "medial_pterygoid": "mp",
        "anterior_temporalis": "at", "middle_temporalis": "mt", "posterior_temporalis": "pt",
        "superior_lateral_pterygoid": "sp", "inferior_lateral_pterygoid": "ip",
        "anterior_digastric": "ad", "anterior_mylohyoid": "am", "posterior_mylohyoid": "pm",
        "geniohyoid": "gh"}
CLOSERS = list(ABBR)[:6]
OPENERS = list(ABBR)[6:]
#: Muscles whose insertion is on the hyoid-side body of the mandible (the distal segment).
HYOID = {"anterior_digastric", "anterior_mylohyoid", "posterior_mylohyoid", "geniohyoid"}
DISTAL = {"medial_pterygoid"} | HYOID
#: Maximum forces (N) as JawModel.assembleMuscles computes them where derived_muscles_mm.csv
#: lacks them or rounds them: the superior head 30 % of the lateral pterygoid whose inferior
#: head (70 %) is 66.9 N (Peck et al. 2000), mylohyoid 177 mm^2 split equally into its anterior and posterior parts, and
#: geniohyoid 80 mm^2 (Buchaillard et al. 2009, J Acoust Soc Am 126:2033-2051), at 40 N/cm^2.
FMAX_EXTRA = {"superior_lateral_pterygoid": 66.9 / 0.7 * 0.3,  # (the csv rounds it, 28.67)
              "anterior_mylohyoid": 177.0 / 100 / 2.0 * 40.0,
              "posterior_mylohyoid": 177.0 / 100 / 2.0 * 40.0,
              "geniohyoid": 80.0 / 100 * 40.0}
FMAX_SOURCE = {
    "superior_lateral_pterygoid": "Peck et al. 2000: 30 % of the lateral pterygoid (the "
                                  "inferior head is 70 %, 66.9 N)",
    "inferior_lateral_pterygoid": "Peck et al. 2000",
    "anterior_digastric": "van Eijden et al. 1997 (Anat Rec 248:464-474) CSA at 40 N/cm^2",
    "anterior_mylohyoid": "Buchaillard et al. 2009: mylohyoid 177 mm^2, half to each part",
    "posterior_mylohyoid": "Buchaillard et al. 2009: mylohyoid 177 mm^2, half to each part",
    "geniohyoid": "Buchaillard et al. 2009: 80 mm^2",
}
#: Tendon-to-fibre length ratios of ArtiSynth's Peck muscles (JawModel.createPeckMuscle);
#: 0 for the openers.
TENDON_RATIO = {"anterior_temporalis": 0.5, "deep_masseter": 0.29, "medial_pterygoid": 0.64,
                "middle_temporalis": 0.48, "posterior_temporalis": 0.51,
                "superficial_masseter": 0.46}
#: The TMJ plane of ArtiSynth's jaw ("forward and downward angle of the tmj plane",
#: JawModel.condylarAngle = 40 deg on both sides).
EMINENCE_ANGLE = 40.0
CONDYLE = (51.78, 31.45, 79.64)


def landmarks(abbr: str) -> list[tuple[float, float, float]]:
    """The two points (mm) of an ArtiSynth l<abbr>.landmarkAscii file."""
    text = (SHARED / f"l{abbr}.landmarkAscii").read_text()
    data = text.split("@1")[-1].split()
    vals = [float(v) * 10.0 for v in data]
    return [tuple(vals[i:i + 3]) for i in range(0, len(vals), 3)]


def attachment(name: str, rows: dict) -> tuple[tuple, tuple, float]:
    """(mandible point, other point, Fmax) of the left muscle, mm and N."""
    if f"{name}_left" in rows:
        r = rows[f"{name}_left"]
        ins = (float(r["mandible_x"]), float(r["mandible_y"]), float(r["mandible_z"]))
        org = (float(r["other_x"]), float(r["other_y"]), float(r["other_z"]))
        return ins, org, FMAX_EXTRA.get(name, float(r["Fmax_N"]))
    # jaw-hyoid muscles: the mandibular point is the higher one (the hyoid lies below)
    a, b = landmarks(ABBR[name])
    ins, org = (a, b) if a[2] > b[2] else (b, a)
    return ins, org, FMAX_EXTRA[name]


def fmt(v) -> str:
    return "[" + ", ".join(repr(round(float(x), 6) + 0.0) for x in v) + "]"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", type=Path, default=DATA / "dynjaw24.toml")
    args = ap.parse_args()
    rows = {r["muscle"]: r for r in csv.DictReader(open(SHARED / "derived_muscles_mm.csv"))}
    base = tomllib.loads((DATA / "pachnicz2021.toml").read_text())
    out: list[str] = []
    w = out.append
    w("# dynjaw24: the ArtiSynth dynjaw jaw with 24 muscles: the 12 closers of pachnicz2021 (with")
    w("# their calibrated secant stiffnesses) plus the superior and inferior lateral pterygoids,")
    w("# anterior digastrics, anterior and posterior mylohyoids and geniohyoids of both sides.")
    w("# Generated by tools/make_dynjaw24.py. The hyoid is held fixed at its rest position")
    w("# (ArtiSynth's fixedLaryngeal model): the suprahyoid muscles pull between the mandible and a")
    w("# fixed hyoid, an approximation (in life the infrahyoids hold the hyoid and it moves).")
    w("")
    w('name = "dynjaw24"')
    w('source = "ArtiSynth dynjaw jaw geometry (Hannam, Stavness, Lloyd & Fels 2008, J Biomech '
      '41:1069-1076; CT of a 35-year-old male), artisynth_models commit bcda2050, '
      'geometry/*.landmarkAscii (cm, x10 -> mm); Fmax from Peck et al. 2000, van Eijden et al. '
      '1997 and Buchaillard et al. 2009 as in ArtiSynth JawModel.java; closer stiffnesses '
      'calibrated as in Pachnicz & Strozyk 2021"')
    w("")
    w("# ArtiSynth axes: +x = subject's left, +y = posterior, +z = superior (mm).")
    w("[frame]")
    w("anterior = [0.0, -1.0, 0.0]")
    w("superior = [0.0, 0.0, 1.0]")
    w("")
    w("# Segments of a bilateral sagittal split osteotomy, as in dynjaw.")
    w("[segments.distal]")
    w("pivot = [0.0, -20.4, 47.0]")
    for side, sx in (("right", -1), ("left", 1)):
        w(f"[segments.proximal_{side}]")
        w(f"pivot = {fmt((sx * CONDYLE[0], CONDYLE[1], CONDYLE[2]))}")
    w("")
    w("# Condyle centres as ball joints (the default support kind). eminence_angle: the TMJ plane")
    w(f"# of ArtiSynth's jaw, {EMINENCE_ANGLE:g} deg forward and down (JawModel.condylarAngle), for")
    w('# the glide of a jaw pose; kind = "eminence" turns a condyle into one on the eminence.')
    for side, sx in (("right", -1), ("left", 1)):
        w(f"[supports.condyle_{side}]")
        w(f'segment = "proximal_{side}"')
        w(f"point = {fmt((sx * CONDYLE[0], CONDYLE[1], CONDYLE[2]))}")
        w("directions = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]")
        w("unilateral = false")
        w(f"eminence_angle = {EMINENCE_ANGLE!r}")
    w("")
    w("# Muscles: insertion = mandibular point, origin = skull (cranium, maxilla) or hyoid point of")
    w("# the ArtiSynth landmark file l<abbr>.landmarkAscii (left; right = mirror x -> -x).")
    w("# pcsa = Fmax / 40 N/cm^2; max_stress = 40. optimal_length: the line length in the closed")
    w("# position (ArtiSynth sets each muscle's optimal length to its rest length,")
    w("# Muscle.resetLengthProps); tendon_ratio: ArtiSynth's Peck-muscle tendon ratio (0 for the")
    w("# openers). The closers carry the pachnicz2021 stiffnesses; the openers have none (they")
    w("# carry no force under the spring criterion, see docs/criteria.md).")
    for side, sx in (("right", -1), ("left", 1)):
        for name in CLOSERS + OPENERS:
            ins, org, fmax = attachment(name, rows)
            ins = (sx * ins[0], ins[1], ins[2])
            org = (sx * org[0], org[1], org[2])
            length = math.dist(ins, org)
            closer = name in CLOSERS
            seg = "distal" if name in DISTAL else f"proximal_{side}"
            other = "hyoid" if name in HYOID else "skull"
            src = "Peck et al. 2000" if closer else FMAX_SOURCE[name]
            w("")
            w(f"# l{ABBR[name]}.landmarkAscii{' (mirrored)' if side == 'right' else ''}; origin "
              f"on the {other}; Fmax = {round(fmax, 4)} N ({src}); line length "
              f"{length:.2f} mm")
            w(f"[muscles.{name}_{side}]")
            w(f'segment = "{seg}"')
            w(f"origin = {fmt(org)}")
            w(f"insertion = {fmt(ins)}")
            w(f"pcsa = {fmax / 40.0!r}")
            if closer:
                w(f"stiffness = {base['muscles'][f'{name}_{side}']['stiffness']!r}")
            w("max_stress = 40.0")
            w(f"optimal_length = {round(length, 6)!r}")
            if TENDON_RATIO.get(name):
                w(f"tendon_ratio = {TENDON_RATIO[name]!r}")
    ld = base["loads"]["bite_right_first_molar"]
    w("")
    w("# Right first-molar bite, as in dynjaw / pachnicz2021 (perpendicular to the occlusal plane;")
    w("# the Step I bite force of the Table 1 clench).")
    w("[loads.bite_right_first_molar]")
    w('segment = "distal"')
    w(f"point = {fmt(ld['point'])}")
    w(f"direction = {fmt(ld['direction'])}")
    w(f"magnitude = {ld['magnitude']!r}")
    # the template mandible and its landmarks, verbatim from pachnicz2021 (comments included)
    text = (DATA / "pachnicz2021.toml").read_text()
    w("")
    w(text[text.index("# The CT-derived template mandible"):].rstrip("\n"))
    args.out.write_text("\n".join(out) + "\n")


if __name__ == "__main__":
    main()
