"""`python -m services.viewer --connect ENDPOINT --port 8080` (the same as `prior viewer`)."""

import sys

from services.viewer.cli import main

if __name__ == "__main__":
    sys.exit(main())
