"""``python -m cogrnav <verb>``: the same as the ``cogrnav`` command.

(``python -m cogrnav.cli`` also works, but runs the CLI module twice -- once as ``__main__`` --
so its log lines are printed twice.)
"""

import sys

from cogrnav.cli import main

sys.exit(main())
