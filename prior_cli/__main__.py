import sys

from prior_cli.main import main

sys.exit(main())
