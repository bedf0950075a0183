"""Reading a user's text file (a scenario or sweep file): one set of checks and
messages for what a user may hand over instead of one (no pydrake here)."""

import os


def read_text_file(path, kind, error):
    """The text of ``path``, or ``error`` (an exception class) saying what is wrong.

    Args:
        path: The file a user named.
        kind: What it should be, for the message ("scenario file", "sweep file").
        error: The exception class to raise (its message names the path).
    """
    if os.path.isdir(path):
        raise error(f"{path} is a folder: give the {kind} (YAML) itself")
    if not os.path.exists(path):
        raise error(f"no {kind} at {path}")
    try:
        with open(path, encoding="utf-8") as f:
            return f.read()
    except UnicodeDecodeError:
        raise error(f"{path} is not a text file: give a {kind} (YAML)") from None
