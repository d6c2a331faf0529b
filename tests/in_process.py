"""Call a script's ``main(argv)`` in this interpreter, as its command line would.

A refusal check (bad input: one line on stderr, exit 2) needs no new interpreter: starting
one costs seconds of imports for a check of microseconds. The script is loaded from its
file under a private module name; its signal handlers and ``sys.argv`` are put back after.
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import signal
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Outcome:
    returncode: int
    stdout: str
    stderr: str


def load_script(name: str):
    """The module of ``scripts/NAME.py``, loaded once per test session."""
    module_name = f"_script_{name}"
    if module_name in sys.modules:
        return sys.modules[module_name]
    spec = importlib.util.spec_from_file_location(module_name, ROOT / "scripts" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    spec.loader.exec_module(module)
    return module


def call_main(name: str, *argv: str) -> Outcome:
    """Run ``scripts/NAME.py ARGV...``'s ``main`` here: its exit status and output."""
    main = load_script(name).main
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    saved_argv = sys.argv
    sys.argv = [str(ROOT / "scripts" / f"{name}.py"), *argv]
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(list(argv))
            except SystemExit as exit_:  # argparse, or a script's own sys.exit
                code = exit_.code if isinstance(exit_.code, int) else 1
    finally:
        sys.argv = saved_argv
        for signum, handler in handlers.items():
            signal.signal(signum, handler)
    return Outcome(int(code or 0), out.getvalue(), err.getvalue())
