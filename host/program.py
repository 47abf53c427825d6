"""The ``canarm`` program's entry point, before anything heavy is imported.

Importing the CLI (numpy, click, python-can, cantools) takes ~0.3 s. A Ctrl-C in that time
used to end in a forty-line ``KeyboardInterrupt`` traceback from deep inside some import:
nothing has started yet, so the program now simply ends, as any Unix program interrupted
there does (killed by SIGINT, exit status 130 in a shell). Once the CLI is loaded, Python's
own handler is back and every interrupt is handled as ``host.cli.main`` says.

Only Python's own handler is swapped: a program started with SIGINT ignored (a background
job of a non-interactive shell) keeps ignoring it. (A Ctrl-C in the interpreter's own
start-up, the ~15 ms before this function runs, is still Python's traceback.)
"""

from __future__ import annotations

import signal


def entry() -> None:
    ours = signal.getsignal(signal.SIGINT) is signal.default_int_handler
    if ours:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
    from host.cli.main import entry as run

    if ours:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    run()
