"""The one error vocabulary of invstat.

Every error the library raises on purpose is an :class:`InvstatError`. Each class carries the exit
code the command-line interface uses for it, so scripts can tell bad input from a failed solve.

==========================  =========  ==================================================
class                       exit code  meaning
==========================  =========  ==================================================
:class:`ModelFileError`     2          a model file is unreadable or breaks the contract
:class:`PlanError`          2          an osteotomy plan has an unknown key or bad value
:class:`PoseError`          2          a jaw pose has a bad key or value, or one the model
                                       cannot apply (a :class:`PlanError`)
:class:`OptionError`        2          a criterion/backend option or CLI value is invalid
:class:`UnknownCriterionError` 2       no criterion is registered under that name
:class:`MechanismError`     3          supports and muscles cannot hold the load at all
:class:`InfeasibleError`    4          the criterion's constraints cannot all be met
:class:`SolverError`        5          a solver failed or returned an unusable answer
==========================  =========  ==================================================
"""

from __future__ import annotations

__all__ = [
    "InfeasibleError",
    "InputError",
    "InvstatError",
    "MechanismError",
    "ModelFileError",
    "OptionError",
    "PlanError",
    "PoseError",
    "SolverError",
    "UnknownCriterionError",
]


class InvstatError(Exception):
    """Base class of every error invstat raises on purpose."""

    exit_code = 1


class InputError(InvstatError, ValueError):
    """Something the user supplied is wrong (exit code 2)."""

    exit_code = 2


class ModelFileError(InputError):
    """A model file (or model mapping) is unreadable or breaks the model-file contract.

    Parameters
    ----------
    message : str
        What is wrong and what is allowed.
    file : str, optional
        The file (or ``"<string>"``) the model came from.
    table : str, optional
        The TOML table, e.g. ``"muscles.superficial_masseter_right"``.
    key : str, optional
        The key inside that table, e.g. ``"insertion"``.
    """

    def __init__(self, message: str, *, file: str | None = None, table: str | None = None,
                 key: str | None = None):
        self.file, self.table, self.key, self.reason = file, table, key, message
        where = []
        if file:
            where.append(str(file))
        if table:
            where.append(f"[{table}]")
        if key:
            where.append(f"key '{key}'")
        prefix = ": ".join([" ".join(where)]) if where else ""
        super().__init__(f"{prefix}: {message}" if prefix else message)


class PlanError(InputError):
    """An osteotomy plan names an unknown key, a missing segment or a non-finite value."""


class PoseError(PlanError):
    """A jaw pose names an unknown key, a bad value, or a key the model cannot apply."""


class OptionError(InputError):
    """A criterion, backend or command-line option is unknown or has an invalid value."""


class UnknownCriterionError(InputError):
    """No criterion is registered under the requested name."""


class MechanismError(InvstatError):
    """The supports and muscles cannot balance the load: the model is a mechanism (exit 3)."""

    exit_code = 3


class InfeasibleError(InvstatError):
    """The criterion's constraints (bounds, unilateral supports, cones) cannot all hold (exit 4)."""

    exit_code = 4


class SolverError(InvstatError):
    """A solver failed, hit a limit or returned an answer that fails the checks (exit 5)."""

    exit_code = 5


class InvstatWarning(UserWarning):
    """A result or input that is valid but deserves a second look (e.g. implausible scale)."""


__all__ += ["InvstatWarning"]
