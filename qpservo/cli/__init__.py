"""The ``qpservo`` command line (``main``) and its command groups."""

from qpservo.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
