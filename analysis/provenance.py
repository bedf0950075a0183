"""Where an analysis table came from (the commit it was made at), and where it goes."""

import subprocess


def short_commit():
    """The checkout's short HEAD commit, or "unknown" outside a git checkout."""
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def emit(lines, out=None):
    """Print a table's lines and, with ``out``, write them there too."""
    text = "\n".join(lines) + "\n"
    print(text)
    if out:
        with open(out, "w") as f:
            f.write(text)
        print(f"wrote {out}")
