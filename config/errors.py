"""The error types every layer raises and the CLI maps to exit codes.

Pure: no I/O. nav/ and vision/ raise these; tools/ turns them into one-line messages.
"""

from __future__ import annotations


class AvlocError(Exception):
    """Base of avloc's own errors: the message is meant for the user, on one line."""

    exit_code = 1


class InputError(AvlocError, ValueError):
    """Malformed input or configuration; the message names the file and field."""

    exit_code = 2


class DegenerateGeometryError(AvlocError, ValueError):
    """The views cannot determine the target (near-parallel rays, behind a camera, ...)."""

    exit_code = 3
