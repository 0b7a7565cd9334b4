"""`python -m linkfab.cli`: the `linkfab` command."""

import sys

from linkfab.cli.main import main

sys.exit(main())
