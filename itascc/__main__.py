import sys

from itascc.cli import main

sys.exit(main())
