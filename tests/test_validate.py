"""The CI smoke variant of the validation report: it runs and writes the report and its plots."""

from __future__ import annotations

from pathlib import Path

import solvers as sv
from bench import validate


def test_smoke_report_is_written(tmp_path: Path) -> None:
    assert validate.main(["--smoke", "--out", str(tmp_path)]) == 0
    text = (tmp_path / "validation.md").read_text()
    assert text.startswith("# Validation report")
    assert "commit" in text and "Every number below comes from this run" in text
    for heading in ("## 1. Wulf Ribelles", "## 2. Hamednia", "## 3. Dehkordi", "## 3b. Dehkordi", "## 4. Rocha",
                    "## 5. All planners"):
        assert heading in text
    if {"analytical", "dp"} <= set(sv.available_planners()):
        assert (tmp_path / "validation" / "eudc_speed.png").stat().st_size > 10_000
        assert (tmp_path / "validation" / "dehkordi_fig8.png").stat().st_size > 10_000
        assert "| eudc |" in text
