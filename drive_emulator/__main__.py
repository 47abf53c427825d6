"""``python -m drive_emulator``: ``canarm-drive``, left without the interpreter's teardown."""

import os
import sys

from .cli import main

try:
    main()
except SystemExit as exc:
    if exc.code is None or isinstance(exc.code, int):
        code = exc.code or 0
    else:
        print(exc.code, file=sys.stderr)
        code = 1
else:
    code = 0
# Everything is written and closed at this point (the runner's records, the summary, the
# bus): leave without the interpreter's teardown of numpy, pymunk and numba, which would
# add to every run's end while the host waits on it.
sys.stdout.flush()
sys.stderr.flush()
os._exit(code)
