import sys

from services.sim_server.cli import main

sys.exit(main())
