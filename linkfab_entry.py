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
        from linkfab.cli import main as run
    except BaseException as e:  # an extension's import turns Ctrl-C into ImportError
        while e is not None:
            if isinstance(e, KeyboardInterrupt):
                _stop(130, "interrupted")
            e = e.__cause__ or e.__context__
        raise
    signal.signal(signal.SIGTERM, previous)  # linkfab.cli installs its own
    return run()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
