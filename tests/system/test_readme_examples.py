"""The README's Python examples run as written (each ```python block, in a fresh interpreter in an
empty folder), and the reading-back recipe it gives reads what they wrote."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[2] / "README.md"
BLOCKS = re.findall(r"^```python\n(.*?)^```", README.read_text(encoding="utf-8"), flags=re.S | re.M)


def test_the_readme_has_python_examples():
    assert BLOCKS, "no ```python block found in README.md"


@pytest.mark.slow
@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i + 1}" for i in range(len(BLOCKS))])
def test_a_readme_example_runs_as_written(code, tmp_path):
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    if "result.save(\"runs/s3\")" in code:  # the recipe after it: read the run back without pandas
        from bilateral.io.records import read_trajectory

        tr = read_trajectory(tmp_path / "runs" / "s3" / "trajectory.parquet")
        assert tr.block("local_q", 2).shape == (len(tr), 2) and tr["remote_x"][-1] == pytest.approx(
            float(proc.stdout.split()[-2]), rel=1e-12)
