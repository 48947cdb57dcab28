"""``python -m applenbv.bench [--quick] [--json FILE] [--plot DIR]``."""

import sys

from applenbv.bench.cli import main

sys.exit(main(["bench", *sys.argv[1:]]))
