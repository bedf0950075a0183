"""The reproduction's Table II: the paper's rows quoted, the toolkit's beside them."""

from analysis.reproduce_paper import NAMES, PAPER_CMU, table_ii


def summary(x, rms):
    true = dict(zip(NAMES, (5, 10, -15, 11.46, -11.46, 5.73), strict=True))
    est = dict(true, x_mm=x)
    return {"true_parameters": true, "estimated_parameters": est, "registration_rms_mm": rms}


def test_table_ii_quotes_the_paper_and_adds_each_example():
    linear = {3: (summary(5.5, 0)["estimated_parameters"], 1.02)}
    table = table_ii({1: summary(5.03, 0.14), 3: summary(4.81, 0.27)}, linear)
    lines = table.splitlines()
    assert lines[2].startswith("| Actual | 1-3 | 5.00 | 10.00 | -15.00 | 11.46")
    # The paper's CMU rows, as printed in its Table II.
    assert "| CMU, paper | 1 | 4.51 | 9.56 | -15.03 | 12.57 | -11.42 | 5.53 | 0.91 |" in lines
    assert "| CMU, paper | 3 | 4.56 | 9.24 | -14.97 | 12.58 | -11.27 | 5.69 | 1.14 |" in lines
    assert any(
        r.startswith("| CMU, this toolkit | 1 | 5.03 |") and r.endswith("| 0.14 |") for r in lines
    )
    assert any("paper's d = F/c | 3 | 5.50" in r and r.endswith("| 1.02 |") for r in lines)
    assert not any("| 4 |" in r for r in lines)  # Example 4 absent: no rows for it
    assert PAPER_CMU[4][6] == 0.74
