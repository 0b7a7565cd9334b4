"""The `linkfab` console script. It lives outside the package so that a Ctrl-C (or a
SIGTERM) while the package and numpy are still being imported ends like one anywhere
else: `linkfab: interrupted`, exit 130 (143), and no traceback."""

import signal
import sys


def _stop(code: int, word: str) -> None:
    try:
        sys.stderr.write(f"linkfab: {word}\n")
        sys.stderr.flush()
    finally:
        import os

        os._exit(code)


def main() -> int:
    previous = signal.signal(signal.SIGTERM, lambda *_: _stop(143, "terminated"))
    try:
        from linkfab.cli.main import main as run
    except BaseException as e:  # an extension's import turns Ctrl-C into ImportError
        while e is not None:
            if isinstance(e, KeyboardInterrupt):
                _stop(130, "interrupted")
            e = e.__cause__ or e.__context__
        raise
    signal.signal(signal.SIGTERM, previous)  # linkfab.cli installs its own
    code = run()
    # the work is done: a Ctrl-C while the interpreter tears the CAD libraries down (about
    # a second) changes nothing, so it must not kill the process without a word
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
