"""``python -m studies.performance``: the benchmarks' commands and the study's ``report``."""

import sys

from studies.performance import main

sys.exit(main())
