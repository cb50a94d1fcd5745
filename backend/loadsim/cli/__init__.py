"""The ``loadsim`` command line."""
