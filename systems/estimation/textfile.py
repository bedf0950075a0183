"""Reading a user's text file (a probe log, a scenario or sweep file): one set of
checks and messages for what a user may hand over instead of one (no pydrake
here)."""

import os


def read_text_file(path, kind, error, form="YAML", hint="", newline=None):
    """The text of ``path``, or ``error`` (an exception class) saying what is wrong.

    Args:
        path: The file a user named.
        kind: What it should be, for the message ("scenario file", "probe log").
        error: The exception class to raise (its message names the path).
        form: What such a file is, for the message ("YAML", "a CSV file").
        hint: Appended to the message of a file that is not text (what to
            do with the binary file the user has).
        newline: As ``open``'s (``""`` for a CSV file).
    """
    if os.path.isdir(path):
        raise error(f"{path} is a folder: give the {kind} ({form}) itself")
    if not os.path.exists(path):
        raise error(f"no {kind} at {path}")
    try:
        with open(path, encoding="utf-8", newline=newline) as f:
            return f.read()
    except UnicodeDecodeError:
        raise error(f"{path} is not a text file: give a {kind} ({form}){hint}") from None
