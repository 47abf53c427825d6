"""The interval type-2 fuzzy system of the AT2FSMC: sets, type reducers, the rule base.

``sets`` (membership functions, IT2 sets, input partitions), ``reducers`` (the scalar type
reducers), ``paper`` ([P]'s Table 1), ``batch`` (the numpy path, the reference), ``system``
(``IT2FLS``, ``paper_fls``) and ``kernel`` (the compiled path, numba, loaded on first use).
"""

from host.controllers.fuzzy.batch import FLSOutput
from host.controllers.fuzzy.paper import (
    PAPER_LABEL_VALUES,
    PAPER_LABELS,
    PAPER_RULE_TABLE,
    paper_rule_base,
)
from host.controllers.fuzzy.reducers import eiasc, ekm, exhaustive, km, nie_tan
from host.controllers.fuzzy.sets import InputPartition, IT2Set, TrapezoidMF, blurred_triangle_sets
from host.controllers.fuzzy.system import IT2FLS, REDUCERS, paper_fls

__all__ = [
    "PAPER_LABELS",
    "PAPER_LABEL_VALUES",
    "PAPER_RULE_TABLE",
    "REDUCERS",
    "FLSOutput",
    "IT2FLS",
    "IT2Set",
    "InputPartition",
    "TrapezoidMF",
    "blurred_triangle_sets",
    "eiasc",
    "ekm",
    "exhaustive",
    "km",
    "nie_tan",
    "paper_fls",
    "paper_rule_base",
]
