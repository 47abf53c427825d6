"""The paper's rule base: [P]'s labels, its Table 1, and the 25 rules as index arrays.

Labels are indexed ``NB, NS, ZE, PS, PB = 0..4``. Rule ``j = 5 * i_sdot + i_s``: the table
read from its bottom row (sdot = NB) to its top row (sdot = PB), each row from s = NB to
s = PB. The odd symmetry of Table 1 then reads ``label_values[24 - j] == -label_values[j]``.
"""

from __future__ import annotations

from typing import Final

import numpy as np
import numpy.typing as npt

__all__ = ["PAPER_LABELS", "PAPER_LABEL_VALUES", "PAPER_RULE_TABLE", "paper_rule_base"]

PAPER_LABELS: Final[tuple[str, ...]] = ("NB", "NS", "ZE", "PS", "PB")
PAPER_LABEL_VALUES: Final[tuple[float, ...]] = (-1.0, -0.5, 0.0, 0.5, 1.0)

# [P]'s Table 1, exactly as printed: rows are sdot from PB (top) to NB (bottom), columns are
# s from NB to PB, entries are the consequent labels.
PAPER_RULE_TABLE: Final[tuple[tuple[str, ...], ...]] = (
    ("ZE", "PB", "PB", "PB", "PB"),  # sdot = PB
    ("NS", "ZE", "PS", "PS", "PB"),  # sdot = PS
    ("NB", "NS", "ZE", "PS", "PB"),  # sdot = ZE
    ("NB", "NS", "NS", "ZE", "PS"),  # sdot = NS
    ("NB", "NB", "NB", "NB", "ZE"),  # sdot = NB
)


def paper_rule_base() -> tuple[npt.NDArray[np.intp], npt.NDArray[np.float64]]:
    """[P]'s Table 1 as ``(antecedents (25, 2) int, label_values (25,) float)``.

    ``antecedents[j] = (i_s, i_sdot)``: column 0 indexes the s set (input 1), column 1 the
    sdot set (input 2), both into ``PAPER_LABELS`` (NB..PB = 0..4). Rule order
    ``j = 5 * i_sdot + i_s``. ``label_values[j]`` is ``v(label)`` in (-1, -0.5, 0, 0.5, 1),
    so the AT2FSMC's initial consequents are ``q(0) = k_mu * label_values``.
    """
    value = dict(zip(PAPER_LABELS, PAPER_LABEL_VALUES, strict=True))
    n = len(PAPER_LABELS)
    ante = np.empty((n * n, 2), dtype=np.intp)
    vals = np.empty(n * n, dtype=np.float64)
    for i_sdot in range(n):
        row = PAPER_RULE_TABLE[n - 1 - i_sdot]  # the table's top row is sdot = PB
        for i_s in range(n):
            j = n * i_sdot + i_s
            ante[j] = (i_s, i_sdot)
            vals[j] = value[row[i_s]]
    return ante, vals
