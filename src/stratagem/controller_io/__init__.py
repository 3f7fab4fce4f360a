"""Controller files (being split into modules; see read.py)."""

from stratagem.controller_io.read import *  # noqa: F403
from stratagem.controller_io.read import (  # noqa: F401
    FORMAT, PROB_ATOL, StochasticController, check_matches, controller_from_dict,
    controller_to_dict, dumps, load_controller, parse_json, save_controller)
