"""``python -m icr_jax``: the ``icr-jax`` command line."""
import sys

from .cli import main

sys.exit(main())
