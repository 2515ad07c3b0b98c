"""The ``capsule-fem`` command line: parse, call the library, map its errors to exit codes.

Nothing in the library imports this package.
"""
from .main import build_parser, main

__all__ = ["build_parser", "main"]
