"""``facemap report``'s HTML page: Table 2 (Eq. 2), Fig. 10, Figs. 3 and 6 and Fig. 7 with their numbers (§4).

The sections are made from the figures' files and ``report.json``'s content, for ``evaluate.page``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any


def report_sections(out: Path, result: Mapping[str, Any], trajectories_title: str) -> list[dict[str, Any]]:
    """The page's sections for a report folder ``out`` holding the PNGs ``facemap report`` writes."""
    kind = str(result.get("model_kind", "action_specific")).replace("_", "-")
    numbers: dict[str, Any] = {f"orthogonality (Eq. 2), mean off-diagonal, {kind} model": result["mean_off_diagonal"]}
    if "mean_off_diagonal_standard" in result:
        numbers["orthogonality (Eq. 2), mean off-diagonal, standard model of the same frames"] = \
            result["mean_off_diagonal_standard"]
    isolation = result.get("isolation_in_region") or {}
    correlations = result.get("correlations") or {}
    rows = [[a, isolation.get(a, math.nan)] + ([correlations.get(a, math.nan)] if correlations else [])
            for a in result.get("actions", [])]
    columns = ["action", "share of its mode's change inside its region (Fig. 10)"] + (
        ["r against the truth (Fig. 7)"] if correlations else [])
    modes = ([(out / "modes_standard.png", "Fig. 3: the standard model's first modes mix the actions."),
              (out / "modes_action_specific.png", "Fig. 6: the action-specific model's first modes are local to "
                                                  "a region.")]
             if (out / "modes_action_specific.png").is_file() else [(out / "modes.png", "Fig. 3: first modes.")])
    return [
        {"title": "Summary", "numbers": numbers,
         "tables": [{"caption": "Per action", "columns": columns, "rows": rows}],
         "links": [("all the numbers (report.json)", str(out / "report.json"))]},
        {"title": "Table 2: orthogonality of the action modes (Eq. 2)", "figures": [(
            out / "orthogonality.png", "M(c_i, c_j) between the appearance parameters of the action-specific "
                                       "images; 0 is orthogonal. The paper's Table 2 averages 0.13 off the diagonal.")]},
        {"title": "Fig. 10: isolation of the action modes", "figures": [(
            out / "isolation.png", "Texture change (heat) and shape offsets (arrows) from the mean with each action "
                                   "mode at its training limit.")]},
        {"title": "Figs. 3 and 6: modes of variation", "figures": modes},
        {"title": "Fig. 7: action trajectories", "figures": [(out / "trajectories.png", trajectories_title)]},
    ]


__all__ = ["report_sections"]
