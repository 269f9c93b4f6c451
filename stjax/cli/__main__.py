"""``python -m stjax.cli`` (the same as the ``stjax`` script)."""

import sys

from . import main

if __name__ == "__main__":  # not when a spawned worker process (stjax demo --jobs) imports this module
    sys.exit(main())
