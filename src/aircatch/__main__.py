import sys

from aircatch.cli import main

sys.exit(main())
