"""``python -m icr_jax.cli``: the ``icr-jax`` command line."""
import sys

from icr_jax.cli._main import main

sys.exit(main())
