"""Every numerical tolerance of invstat, in one place.

Change them here (or pass the documented keyword where a function takes one); nothing else in the
package hard-codes a tolerance.
"""

from __future__ import annotations

#: Relative singular-value threshold for the rank of the support matrix A_R and of G.
RANK_RTOL = 1e-9
#: A point pair closer than this (mm) is "the same point" (origin == insertion is rejected).
COINCIDENT_MM = 1e-6
#: A direction shorter than this is "zero" and rejected.
ZERO_DIRECTION = 1e-12
#: Equilibrium residual (relative to the load magnitude) below which a solution is accepted.
EQUILIBRIUM_RTOL = 1e-8
#: A spring force below -this (N) counts as "compressed" and is reported.
COMPRESSION_N = 1e-9
#: Reference length (mm) dividing moment rows so force and moment rows are of one scale.
REFERENCE_LENGTH_MM = 100.0
#: Coordinates whose extent is below this (mm) look like metres typed as mm: warn.
IMPLAUSIBLE_EXTENT_MM = 5.0
#: Unit vectors in ``[frame]`` must be unit and orthogonal to this tolerance (after normalising).
FRAME_ORTHOGONALITY = 1e-3
#: Coordinates whose extent is above this (mm) look like micrometres (or a wrong unit): warn.
IMPLAUSIBLE_EXTENT_MAX_MM = 1000.0
#: Any number in a model file larger than this in magnitude is rejected (it would overflow the
#: statics long before it could be a real length, force or stiffness).
MAX_ABS_NUMBER = 1e9
#: Relative slack of the optimal set in the second (tie-break) stage of a non-unique optimum.
FACE_RTOL = 1e-9
#: A force range over the optimal set wider than this (relative to the largest force) makes
#: the optimum non-unique.
NONUNIQUE_RTOL = 1e-6
#: Default largest distance (mm) of a mandibular model point from the mandible surface
#: (``[mesh] tolerance``); the ArtiSynth condyle centres lie 2.4 mm inside theirs.
MESH_POINT_DISTANCE_MM = 3.0
#: A mesh vertex closer than this (mm) to a split plane lies on the cut surface.
MESH_CUT_PLANE_MM = 1e-5
#: Boolean pieces below this fraction of the total volume are slivers and dropped.
MESH_SLIVER_RTOL = 1e-9
