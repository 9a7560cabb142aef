"""Sweep the uncertainty level σ: closed-loop episodes over scenarios × planner variants × σ ×
seeds, one CSV row per episode written as its chunk finishes, resumable, with a summary
table (95 % intervals) and plots. The same as ``jaxnav sweep``; every option is explained by

    python experiments/sweep_uncertainty.py --help

Defaults: paper-fig4a and paper-fig5, variants algorithm1 and mahalanobis, σ = 0.05 ... 0.4,
40 seeds, into ./sweep (about 3 minutes on a 2-core machine).
"""

import sys

from jaxnav.cli import main

if __name__ == "__main__":
    sys.exit(main(["sweep", *sys.argv[1:]]))
