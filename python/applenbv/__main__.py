"""``python -m applenbv``: the same as the ``applenbv`` command."""

from applenbv.cli import main

raise SystemExit(main())
