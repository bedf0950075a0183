"""The reproduction's Table II: the paper's rows quoted, the toolkit's beside them."""

import os
import re

import pytest

from analysis.reproduce_paper import NAMES, PAPER_CMU, table_ii

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def summary(x, rms):
    true = dict(zip(NAMES, (5, 10, -15, 11.46, -11.46, 5.73), strict=True))
    est = dict(true, x_mm=x)
    return {"true_parameters": true, "estimated_parameters": est, "registration_rms_mm": rms}


def test_table_ii_quotes_the_paper_and_adds_each_example():
    linear = {
        "CMU, same probes, paper's d = F/c": {3: (summary(5.5, 0)["estimated_parameters"], 1.02)}
    }
    robust = dict(summary(4.81, 0.27), registration_method="robust")
    table = table_ii({1: summary(5.03, 0.14), 3: robust}, linear)
    lines = table.splitlines()
    assert lines[2].startswith("| Actual | 1-3 | 5.00 | 10.00 | -15.00 | 11.46")
    # The paper's CMU rows, as printed in its Table II.
    assert "| CMU, paper | 1 | 4.51 | 9.56 | -15.03 | 12.57 | -11.42 | 5.53 | 0.91 |" in lines
    assert "| CMU, paper | 3 | 4.56 | 9.24 | -14.97 | 12.58 | -11.27 | 5.69 | 1.14 |" in lines
    assert any(
        r.startswith("| CMU, this toolkit | 1 | 5.03 |") and r.endswith("| 0.14 |") for r in lines
    )
    assert any(r.startswith("| robust, this toolkit | 3 | 4.81 |") for r in lines)
    assert any("paper's d = F/c | 3 | 5.50" in r and r.endswith("| 1.02 |") for r in lines)
    assert not any("| 4 |" in r for r in lines)  # Example 4 absent: no rows for it


def test_the_quoted_cmu_rows_are_the_papers_table_ii():
    """PAPER_CMU against the paper's own LaTeX source (Table II), row by row."""
    tex = os.path.join(REPO, "..", "shared", "reference", "ayvali2016-bo-guided-probing.tex")
    if not os.path.exists(tex):
        pytest.skip(f"{tex} is absent: the shared reference is not on this machine")
    rows = {}
    for line in open(tex, encoding="utf-8"):
        m = re.match(r"\s*CMU&(\d)\s*&(.*?)\\\\", line)
        if m:
            rows[int(m.group(1))] = tuple(float(v) for v in m.group(2).split("&"))
    assert sorted(rows) == [1, 2, 3, 4]
    assert rows == {k: tuple(v) for k, v in PAPER_CMU.items()}


def test_the_reports_prose_quotes_the_run_it_was_written_from(tmp_path):
    """No figure typed into the prose: the condition number and residual it
    explains Example 2 by are the run's, whatever they are."""
    from analysis.reproduce_paper import report_facts, write_report

    s = summary(5.5, 0.81)
    s.update(
        scenario="multimodal_noisy",
        probes=119,
        statuses={"ok": 119},
        map={"rmse_N_per_m": 400.0, "iou": 0.7, "f1": 0.8},
        timings_s={"per_probe": 1.0, "build": 1.0, "ground_truth": 1.0, "simulate": 1.0},
        registration_residual_mm=0.4321,
        registration_condition_number=1234.0,
    )
    summaries = {2: s}
    facts = report_facts(str(tmp_path / "work"), summaries, str(tmp_path / "strategies"))
    path = tmp_path / "REPORT.md"
    write_report(str(path), "(table)", summaries, None, "quasistatic", facts)
    text = path.read_text()
    assert "1234 (this run)" in text and "0.43 mm (this run)" in text
    assert "about 900" not in text and "about 0.55" not in text
