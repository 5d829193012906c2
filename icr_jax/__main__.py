"""``python -m icr_jax``: the ``icr-jax`` command line."""
import sys

from icr_jax.cli._main import main

sys.exit(main())
