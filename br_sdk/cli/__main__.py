import sys

from br_sdk.cli import main

sys.exit(main())
