"""Parameter sweeps (being split into modules; see drumsim/sweep/spec.py for now)."""

from .spec import *  # noqa: F401,F403
from .spec import (_cpu_count, DONE_MARKER, ERROR_LOG, STATUS_FILE, RAN_MARKER, POINT_FILE,  # noqa: F401
                   point_id, pool_threads, plot_key)
