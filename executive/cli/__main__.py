"""``python -m screwdrive.executive.cli``: the ``screwdrive`` command."""

from screwdrive.executive.cli.main import main

raise SystemExit(main())
