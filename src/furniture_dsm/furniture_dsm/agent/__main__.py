"""``python -m furniture_dsm.agent``: compile the control law's kernels and the agent's decision
(:func:`furniture_dsm.agent.decision.warm_up`) into their cache (see furniture_dsm.law.jit)."""

import sys
import time

from ..law.jit import cache_dir
from .decision import warm_up

t0 = time.perf_counter()
warm_up()
print(f"furniture_dsm: control-law and decision kernels ready in {time.perf_counter() - t0:.1f} s ({cache_dir()})",
      file=sys.stderr)
