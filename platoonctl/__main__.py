import sys

from platoonctl.cli import main

sys.exit(main())
