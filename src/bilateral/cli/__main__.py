"""``python -m bilateral.cli``: the ``bilateral`` command."""

from bilateral.cli import main

raise SystemExit(main())
