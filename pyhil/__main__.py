import sys

from pyhil.cli import main

sys.exit(main())
