"""The reproduction examples in their ``--quick`` mode (minutes each: marked ``slow``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


@pytest.mark.parametrize(
    "script",
    [
        "fig2_validation.py",
        "fig3b_tilt.py",
        "fig4_shapes.py",
        "fig5_phase.py",
        "fig6_trapping.py",
        "fig7_friction.py",
        "fig8_sorting.py",
        "convergence.py",
        "flow_depth.py",
        "flow_streamlines.py",
        "flow_map.py",
        "jeffery.py",
        "wall_floor.py",
        "wall_post.py",
        "deep_obstacle.py",
        "suspension_sorting.py",
        "dld_periodic.py",
        "periodic_settling.py",
    ],
)
def test_example_quick_mode_writes_its_figure_and_table(script: str, tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["FIBERRS_CACHE_DIR"] = str(tmp_path / "cache")
    subprocess.run(
        [sys.executable, str(EXAMPLES / script), "--quick", "--out", str(tmp_path)],
        check=True,
        env=env,
        cwd=tmp_path,
        timeout=3600,
    )
    pngs = list(tmp_path.glob("*.png"))
    csvs = list(tmp_path.glob("*.csv"))
    assert pngs and all(p.stat().st_size > 10_000 for p in pngs)
    assert csvs and all(len(p.read_text().splitlines()) >= 2 for p in csvs)
