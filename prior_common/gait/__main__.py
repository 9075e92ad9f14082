"""python -m prior_common.gait {build,plot,sweep} … (the same as `prior gait …`)."""

from prior_common.gait.cli import main

raise SystemExit(main())
