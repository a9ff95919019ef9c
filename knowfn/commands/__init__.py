"""Sub-commands of the ``knowfn`` CLI (see :mod:`knowfn.cli`)."""
