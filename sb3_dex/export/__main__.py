"""Entry point of ``python -m sb3_dex.export`` (the CLI lives in :mod:`sb3_dex.export.cli`)."""

import sys

from sb3_dex.export.cli import main

sys.exit(main())
