"""``python -m studies``: run the registered studies and write the combined report.

::

    python -m studies reproduce [--quick | --full] [--out results] [--jobs N]
                                [--backend loky|dask] [--scheduler ADDRESS] [--only NAME ...]
                                [--quiet]
    python -m studies list

See :mod:`studies.reproduce`. Each study also runs on its own, ``python -m studies.<name>``,
with the command line its Config generates (``--help`` lists the options and their defaults).
"""

import sys

from studies.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
