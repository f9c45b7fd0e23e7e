import sys

from studies.herder import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
