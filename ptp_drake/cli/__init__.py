"""Command line: ``ptp-drake simulate | stability | table2 | maps | reproduce``; one module per command."""

from .main import build_parser, main

__all__ = ["build_parser", "main"]
