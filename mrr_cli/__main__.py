"""``python -m mrr_cli``: the ``mrr`` command."""

import sys

from mrr_cli.main import main

sys.exit(main())
