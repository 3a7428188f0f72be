"""Where the team's real mocap lives, and the skip for machines without it."""
from pathlib import Path

import pytest

SHARED_MOTIONS = Path(__file__).resolve().parents[1].parent / "shared" / "motions"

requires_shared = pytest.mark.skipif(
    not SHARED_MOTIONS.is_dir(),
    reason=f"needs the team's mocap in {SHARED_MOTIONS} (../shared/motions beside the checkout)",
)
