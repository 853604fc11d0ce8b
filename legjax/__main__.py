import sys

from legjax.cli import main

sys.exit(main())
