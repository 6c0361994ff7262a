"""``python -m s3_eval``: the ``./s3 eval`` command (``s3_eval.cli``)."""

import sys

from s3_eval.cli import main

sys.exit(main())
