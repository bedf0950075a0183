"""A sweep's table and curves from its results file: ``diagrams.sweep.report``
(the product's), under the name the reports have always used.

    python -m analysis.sweep_report results/sweeps/NAME/results.csv [--out DIR]
"""

import sys

from diagrams.sweep.report import main

if __name__ == "__main__":
    sys.exit(main())
