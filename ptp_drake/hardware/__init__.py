"""A real cell over LCM: the interface's messages, the servo and cell halves of the arm loop (docs/hardware.md).

This package's ``__init__`` imports nothing.
"""
