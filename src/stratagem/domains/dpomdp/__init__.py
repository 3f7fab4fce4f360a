"""Reader for MADP's ``.dpomdp`` format (being split into modules; see reader.py)."""

from stratagem.domains.dpomdp.reader import *  # noqa: F403
from stratagem.domains.dpomdp.reader import (  # noqa: F401
    DATA_DIR, IndexRangeError, builtin_problems, load_dpomdp, parse_dpomdp, problem_path)
