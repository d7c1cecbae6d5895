"""The ``jedp`` command line."""
