import sys

from timesim.cli.main import main

sys.exit(main())
