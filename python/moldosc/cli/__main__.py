import sys

from moldosc.cli import main

sys.exit(main())
