import sys

from rx90tui.commands import main

sys.exit(main())
