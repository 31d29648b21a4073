"""Two-stage progressive optimal control allocation (paper Sections 4-5).

- :mod:`.ahp`: SC-AHP weights (Eq. 8-13), self-correction, expert-system blending;
- :mod:`.stage1`: Eq. 7 subject to Eq. 2 (wind angles and body thrust);
- :mod:`.stage2`: Eq. 18 subject to Eq. 14/15 and the Eq. 17 moment range;
- :mod:`.limits`: the Eq. 19 clamp, the Eq. 17 range, the Eq. 20 hand-off, the fan switch;
- :mod:`.backends`: CasADi SQP (default) and scipy SLSQP behind one signature;
- :mod:`.allocator`: :class:`TwoStageAllocator`, one call (or two halves) per control cycle.
"""

from .allocator import TwoStageAllocator
from .config import AllocationConfig, default_config
from .records import (
                      EFFECTOR_NAMES,
                      AllocationResult,
                      EffectorState,
                      FlightState,
                      MomentDemand,
                      SolveInfo,
                      Stage1Result,
                      Stage2Result,
                      TranslationalDemand,
                      Wrench,
)
from .stage1 import Stage1Allocator
from .stage2 import Stage2Allocator

__all__ = [
    "TwoStageAllocator", "Stage1Allocator", "Stage2Allocator", "AllocationConfig", "default_config",
    "EFFECTOR_NAMES", "AllocationResult", "EffectorState", "FlightState", "MomentDemand", "SolveInfo",
    "Stage1Result", "Stage2Result", "TranslationalDemand", "Wrench",
]
