"""What a finished search's before/after numbers say about the found body, and when to distrust it.

The searched objective is the imitation return until the first failure, so a body can score
higher by getting further into a clip it still fails, and a body that is good at one clip may
have lost ordinary motion. Two checks catch the cases seen in practice (docs/results.md,
session 10: CMA-ES's best body for the climbing clip ``01_14`` is a 2.75 m, 186 kg giant that
follows the clip with twice the base body's MPJPE and keeps 11% of the test split):

- kept: the found body's test-split success as a fraction of the base body's; the paper's
  Table 3 asks for >= 90%.
- tracks closer: the found body's target MPJPE is below the base body's.
"""
from __future__ import annotations

import math

KEEP_BAR = 0.9
"""Least fraction of the base body's test-split success a found body should keep (Table 3)."""


def _ratio(num: float, den: float) -> float:
    return num / den if den and math.isfinite(den) and math.isfinite(num) else float("nan")


def search_checks(report: dict, *, keep_bar: float = KEEP_BAR) -> dict:
    """``report``: {"base"|"best": {"target"|"test_split": {"success_rate", "mpjpe", ...}}}.
    Returns the MPJPE drop on the targets (1 - found/base), the test-split success kept
    (found/base), whether each check passes, and a warning sentence for each that fails."""
    if not 0.0 < keep_bar <= 1.0:
        raise ValueError(f"keep_bar must be in (0, 1], got {keep_bar}")
    try:
        bt, ft = report["base"]["target"], report["best"]["target"]
        bs, fs = report["base"]["test_split"], report["best"]["test_split"]
    except KeyError as err:
        raise ValueError(f"report: expected base/best x target/test_split, missing {err}") from None
    drop = 1.0 - _ratio(ft["mpjpe"], bt["mpjpe"])
    kept = _ratio(fs["success_rate"], bs["success_rate"])
    keeps = bool(kept >= keep_bar) if math.isfinite(kept) else bool(fs["success_rate"] >= bs["success_rate"])
    closer = bool(ft["mpjpe"] < bt["mpjpe"]) if math.isfinite(drop) else False
    warnings = []
    if not keeps:
        warnings.append(
            f"the found body keeps {fs['success_rate']:.0%} test-split success against the base body's "
            f"{bs['success_rate']:.0%} (below {keep_bar:.0%} of it): it lost general motion; search "
            f"again with --keep-weight (e.g. 0.05) to score general clips too")
    if not closer:
        warnings.append(
            f"the found body follows the targets less closely (MPJPE {bt['mpjpe']:.1f} -> "
            f"{ft['mpjpe']:.1f} mm): its higher return comes from getting further before failing, "
            f"not from tracking")
    return {"mpjpe_drop": drop, "test_kept": kept, "keeps_general_motion": keeps,
            "tracks_closer": closer, "keep_bar": keep_bar, "warnings": warnings}
