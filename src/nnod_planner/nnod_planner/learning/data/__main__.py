"""`python -m nnod_planner.learning.data` runs nnod-collect."""
import sys

from .collect import main

sys.exit(main())
