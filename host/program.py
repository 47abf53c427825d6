"""The ``canarm`` program's entry point, before anything heavy is imported.

A Ctrl-C while the CLI (numpy, click, python-can, cantools) is being imported ends the
program as any Unix program interrupted there does (killed by SIGINT, exit status 130 in a
shell), not with a ``KeyboardInterrupt`` traceback from inside an import: nothing has
started yet. Once the CLI is loaded, Python's own handler is back and every interrupt is
handled as ``host.cli`` says. Only Python's own handler is swapped: a program started with
SIGINT ignored (a background job of a non-interactive shell) keeps ignoring it.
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
