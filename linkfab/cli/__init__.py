"""The `linkfab` command line."""

from linkfab.cli.main import main

__all__ = ["main"]
