"""Sub-commands of the ``segtrack`` CLI (see ``segtrack/cli.py``)."""
