"""``weighted``: a weighted sum of other optimisation criteria (e.g. Osborn & Baragar).

Option ``terms`` is a table ``{criterion = weight}``, e.g. ``{min_force = 1.0,
min_joint_reaction = 0.01}`` (the weights carry the units: sum F is in N, sum |R|^2 in N^2);
``term_options`` gives options of the terms by name (``{polynomial = {p = 3}}``). Any registered
optimisation criterion can be a term, plug-ins included; the common options (bounds, supports,
friction, backend) are this criterion's and apply to the whole problem.
"""

from __future__ import annotations

from invstat import (
    COMMON_OPTIONS,
    Interval,
    MappingOf,
    OptimisationCriterion,
    Option,
    OptionError,
    get_criterion,
)

#: ``{criterion = weight}``: finite weights >= 0, at least one term (the names are looked up
#: when the problem is built).
TERMS = MappingOf(Interval(float, 0, None), key="criterion", min_len=1,
                  description="a table {criterion = weight >= 0} with at least one entry")
#: ``{criterion = {option = value}}``: the options of each term (checked by the term itself).
TERM_OPTIONS = MappingOf(MappingOf(None, key="option"), key="criterion",
                         description="a table {criterion = {option = value}}")


class Weighted(OptimisationCriterion):
    """sum_k w_k f_k(F, R)."""

    name = "weighted"
    description = "weighted sum of criteria, option terms = {name = weight} (Osborn & Baragar)"
    options = (
        Option("terms", {"min_force": 1.0, "min_joint_reaction": 0.01}, TERMS,
               doc="the criteria and their weights"),
        Option("term_options", {}, TERM_OPTIONS, doc="options of the terms"),
    )

    def _term_instances(self):
        common = {o.name for o in COMMON_OPTIONS}
        out = []
        for name, weight in self.params["terms"].items():
            cls = get_criterion(name)
            if not issubclass(cls, OptimisationCriterion):
                raise OptionError(f"criterion 'weighted': term {name!r} is not an optimisation "
                                  "criterion (it has no objective to weight)")
            if cls is Weighted:
                raise OptionError("criterion 'weighted': a term cannot itself be 'weighted'")
            opts = dict(self.params["term_options"].get(name, {}))
            clash = sorted(set(opts) & common)
            if clash:
                raise OptionError(f"criterion 'weighted': set {', '.join(clash)} on 'weighted' "
                                  f"itself, not in term_options.{name}")
            out.append((cls(**opts), float(weight)))
        unknown = sorted(set(self.params["term_options"]) - set(self.params["terms"]))
        if unknown:
            raise OptionError(f"criterion 'weighted': term_options names {', '.join(unknown)}, "
                              "which is not in terms")
        return out

    def uses_reactions(self) -> bool:
        return any(c.uses_reactions() for c, _ in self._term_instances())

    def objective(self, b):
        return sum(w * c.objective(b) for c, w in self._term_instances())

    def separable(self, b):
        """The weighted sum of the terms' separable costs (None unless every term has one)."""
        costs = [(c.separable(b), w) for c, w in self._term_instances() if w > 0]
        if not costs or any(cost is None for cost, _ in costs):
            return None
        total = costs[0][0].scaled(costs[0][1])
        for cost, w in costs[1:]:
            total = total + cost.scaled(w)
        return total
