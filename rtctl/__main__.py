import sys

from rtctl.app.cli import main

sys.exit(main())
