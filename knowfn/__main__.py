"""``python -m knowfn`` is the ``knowfn`` command."""

from knowfn.cli import main

raise SystemExit(main())
