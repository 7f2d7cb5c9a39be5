import sys

from timesim.cli import main

sys.exit(main())
