"""Where an analysis table came from: the commit it was made at."""

import subprocess


def short_commit():
    """The checkout's short HEAD commit, or "unknown" outside a git checkout."""
    try:
        return subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
