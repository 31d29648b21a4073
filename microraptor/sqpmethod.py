"""CasADi's ``sqpmethod`` as this project runs it: the ``qrqp`` QP solver, exact Hessian, quiet.

Both of the core's SQP solves use it, the allocation's (Eq. 5-6) and the plant's trim;
CasADi's virtual machine and ``qrqp`` use no BLAS, so their answers do not follow the
host's BLAS thread count.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

QUIET = {
    "print_header": False, "print_iteration": False, "print_time": False, "print_status": False,
    "error_on_fail": False,
}
QP_QUIET = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False}


def sqpmethod_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """The sqpmethod options: qrqp, exact Hessian, quiet, then ``options`` (``qpsol_options`` merged)."""
    opts: dict[str, Any] = {"qpsol": "qrqp", "hessian_approximation": "exact", **QUIET}
    user = dict(options)
    opts["qpsol_options"] = {**QP_QUIET, **dict(user.pop("qpsol_options", {}))}
    opts.update(user)
    return opts
