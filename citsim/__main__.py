import sys

from citsim.cli import main

sys.exit(main())
