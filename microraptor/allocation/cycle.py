"""The allocation cycle as CasADi graphs: stage 1 and stage 2 with their retries, one function each.

:class:`~.allocator.TwoStageAllocator` runs a cycle on floats, one solve at a time; this module
builds the same cycle, from the same law functions (:mod:`.limits`, :mod:`.ahp`, the stage-1
and stage-2 helpers, the NLPs of :mod:`._problems`), as two CasADi functions of packed vectors:

* ``allocation_stage1(memory, inputs, tuning, vehicle) -> (outputs, memory)``: the fan-model
  switch, the task memberships and AHP weights, the rate and position windows, the warm-started
  stage-1 solve, its cold retry where the warm one did not converge, the fallback, and the
  self-correction;
* ``allocation_stage2(memory, moments, tuning, vehicle) -> (outputs, memory)``: the stage-2
  search over its starts (warm, component guess, previous command, middle of the windows; a
  stall just off the box once more from inside it) and its convexified rescue, Eq. 19 and
  Eq. 20, the self-correction.

The memory (:data:`MEMORY`) holds everything a cycle leaves for the next: the previous
commands, the warm starts, the self-correction's log multipliers, the fan switch, and what the
second half takes from the first.  All zeros is a fresh allocator.  ``tuning`` is the allocation
data in :func:`~.config.flat_table` order, then ``alpha_balance`` (0: -gamma, 1: zero);
``vehicle`` the vehicle data in ``to_flat`` order.

A solve's exit (converged, stalled, iteration limit) is read as the compiled solver reports it:
the solver's C is patched to leave its iteration count and the infeasibilities it tested in
``lam_p`` (:mod:`.backends.casadi_codegen`), so the graph's decisions are the compiled back
end's to the bit.  The graph is therefore only meaningful compiled (:func:`cycle_libraries`); the
interpreted CasADi and the SLSQP back ends run the cycle on floats, and so does an SLSQP rescue,
which has no graph form.  Each branch is a function of its own arguments that runs only where it
is taken (:func:`~.graph_tools.when`), so a cycle solves no more than the float allocator does.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import fields
from typing import Any

from .. import frames
from ..aero import default_aero
from ..ops import casadi_ops
from ..params import VehicleParams
from ..plant import symbolic_params
from ..propulsion import effector_wrench
from . import ahp
from ._common import EXACT_TOL, predicted_start
from ._problems import (
    STAGE1_X,
    STAGE2_NSLACK_OFF,
    STAGE2_NSLACK_ON,
    eq2_function,
    stage1_nlp,
    stage2_nlp_fan_off,
    stage2_nlp_fan_on,
)
from .backends.nlp import NLPDefinition
from .config import AllocationConfig, Strategy, _fields_of, config_of_flat, default_config, flat_table
from .graph_tools import GraphSolve, Layout, casadi_module, clip, graph_solvers, largest, select, when
from .limits import Window, effector_windows, fan_switch, finite_or, moment_range, surface_handoff
from .records import EFFECTOR_NAMES
from .stage1 import engines_thrust, into_cone, nozzle_tangent, stage1_bounds, thrust_at_angles, vane_reach
from .stage2 import CONVEXIFIED, SAT_TOL, SLACK_TOL, component_guess, pairing_weight

INF = math.inf
STATUS = ("Solve_Succeeded", "Search_Direction_Becomes_Too_Small", "Maximum_Iterations_Exceeded",
          "Non_Finite_Result")
"""A solve's exit by its code in the graph's outputs."""

_ON_IDX, _OFF_IDX = (0, 1, 2, 3, 4, 5), (0, 1, 3, 4)


def _table_sizes() -> tuple[int, int]:
    """Entries of the stage-1 and stage-2 AHP schedule tables (tasks times log priorities a task):
    fixed by the data's shape (every strategy has the same tasks and matrix sizes)."""
    strat = default_config().strategy(None)

    def size(stage: int) -> int:
        ng, blocks = ahp.schedule_shape(strat, stage)
        return len(strat.tasks) * (ng + blocks[-1][1])

    return size(1), size(2)


def _memory_layout() -> Layout:
    s1, on, off = stage1_nlp(default_aero), stage2_nlp_fan_on(), stage2_nlp_fan_off()
    n1, g1, non, gon, noff, goff = s1.nx, s1.ng, on.nx, on.ng, off.nx, off.ng
    t1, t2 = _table_sizes()
    return Layout((
        # the AHP schedule tables, from the tuning (fixed parameters) at a run's first cycle
        ("tables_has", 1), ("table1", t1), ("table2", t2),
        ("s1_has", 1), ("s1_cmd", 6), ("s1_warm", 1), ("s1_x", n1), ("s1_lam_x", n1), ("s1_lam_g", g1),
        ("s1_x_prev", n1), ("s1_prev", 1),
        ("gk_has", 1), ("gk", 1), ("sc1_group", 3), ("sc1_sub", 9), ("sc1_on", 1),
        ("s2_has", 1), ("s2_cmd", 8),
        ("on_warm", 1), ("on_x", non), ("on_lam_x", non), ("on_lam_g", gon), ("on_x_prev", non), ("on_prev", 1),
        ("off_warm", 1), ("off_x", noff), ("off_lam_x", noff), ("off_lam_g", goff), ("off_x_prev", noff),
        ("off_prev", 1),
        ("sc2_group", 2), ("sc2_sub", 6), ("sc2_on", 1),
        ("fan_active", 1), ("fan_held", 1), ("engines_short", 1),
        # what stage 2 takes from stage 1 of the same cycle
        ("forces", 3), ("memberships", 5), ("V", 1), ("measured", 8), ("dt", 1),
    ))


MEMORY = _memory_layout()
"""The allocator's memory between cycles (all zeros: fresh)."""

STAGE1_INPUTS = Layout((("demand", 8), ("state", 9), ("fan_on", 1), ("measured", 8), ("dt", 1)))
"""Stage 1's inputs: ``(Vdot_des, chidot_des, gammadot_des, ax_des, ay_des, az_des, gamma_k, chi_k)``,
the flight state ``(V, gamma, chi, alpha, beta, mu, p, q, r)``, the fan enable, the measured
effectors (:data:`~.records.EFFECTOR_NAMES`) and the control period (s)."""

STAGE1_OUTPUTS = Layout((("command", 6), ("weights", 9), ("memberships", 5), ("out_of_range", 6),
                         ("fan_active", 1), ("residual", 1), ("success", 1), ("status", 1),
                         ("iterations", 1), ("fallback", 1)))
STAGE2_OUTPUTS = Layout((("commands", 8), ("demand", 6), ("achieved", 6), ("saturated", 8),
                         ("moment_range", 4), ("weights", 6), ("out_of_range", 6), ("fan_active", 1),
                         ("success", 1), ("status", 1), ("iterations", 1), ("fallback", 1)))


def graph_key(cfg: AllocationConfig) -> tuple[Any, ...]:
    """What the graphs are built from besides their inputs: the data :func:`flat_table` leaves out."""
    def fixed(rec: Any, record: str) -> tuple[Any, ...]:
        tunable = set(_fields_of(record))
        return tuple((f.name, getattr(rec, f.name)) for f in fields(rec)
                     if f.name not in tunable and f.name != "ranges")

    ranges = tuple((r.name, r.group, r.index) for r in cfg.stage1.ranges + cfg.stage2.ranges)
    return (fixed(cfg.stage1, "stage1"), fixed(cfg.stage2, "stage2"), ranges,
            tuple(sorted((k, repr(v)) for k, v in cfg.casadi_options.items())))


# --------------------------------------------------------------------------- the two halves
_FUNCTIONS: dict[tuple[Any, ...], tuple[Any, Any, list[str]]] = {}


def cycle_functions(cfg: AllocationConfig, strategy: str | None = None) -> tuple[Any, Any, list[str]]:
    """The two halves of the allocation cycle as CasADi functions, and the tuning names they take.

    ``allocation_stage1(memory, inputs, tuning, vehicle) -> (outputs, memory)`` and
    ``allocation_stage2(memory, moments, tuning, vehicle) -> (outputs, memory)``
    (:data:`MEMORY`, :data:`STAGE1_INPUTS`, :data:`STAGE1_OUTPUTS`, :data:`STAGE2_OUTPUTS`).
    Built once per :func:`graph_key`.
    """
    key = (graph_key(cfg), tuple(p.name for p in flat_table(cfg, strategy)))
    if key not in _FUNCTIONS:
        _FUNCTIONS[key] = _build(cfg, strategy)
    return _FUNCTIONS[key]


def _build(cfg: AllocationConfig, strategy: str | None) -> tuple[Any, Any, list[str]]:
    ca = casadi_module()
    ops = casadi_ops()
    n_veh = len(symbolic_params(lambda n: 0.0)[1])
    tnames = flat_table(cfg, strategy)
    n_tune = len(tnames) + 1
    MEM, IN1 = ca.MX.sym("memory", MEMORY.length), ca.MX.sym("inputs", STAGE1_INPUTS.length)
    M2 = ca.MX.sym("moments", 3)
    TUNE, VEH = ca.MX.sym("tuning", n_tune), ca.MX.sym("vehicle", n_veh)
    index = {p.name: i for i, p in enumerate(tnames)}
    names = list(index)
    c = config_of_flat(cfg, lambda n: TUNE[index[n]], strategy)
    alpha_balance = TUNE[n_tune - 1]
    kv = iter(range(n_veh))
    vp, _ = symbolic_params(lambda n: VEH[next(kv)])
    veh = [VEH[i] for i in range(n_veh)]
    solvers = graph_solvers(cfg)
    S1 = solvers["stage1"]
    assert S1 is not None
    strat = c.strategy(None)

    def tables(tune: Any) -> list[Any]:
        """Both stages' schedule tables (flat) of the tuning ``tune``: ~300 logarithms, once a run."""
        st = config_of_flat(cfg, lambda n: tune[index[n]], strategy).strategy(None)
        return [x for k in (1, 2) for row in ahp.schedule_table(st, k, ops)[0] for x in row]

    mem = MEMORY.unpack(MEM)
    ready = when("allocation_tables", mem["tables_has"][0] < 0.5, tables, [TUNE],
                 [*mem["table1"], *mem["table2"]])
    ready = ca.vertsplit(ready)
    mem.update({"tables_has": [1.0], "table1": ready[:MEMORY.size("table1")],
                "table2": ready[MEMORY.size("table1"):]})

    y1, m1 = _stage1(c, strat, alpha_balance, vp, veh, S1, mem, STAGE1_INPUTS.unpack(IN1), ops)
    f1 = ca.Function("allocation_stage1", [MEM, IN1, TUNE, VEH], [ca.vertcat(*y1), ca.vertcat(*m1)],
                     ["memory", "inputs", "tuning", "vehicle"], ["outputs", "memory_next"])
    y2, m2 = _stage2(c, strat, vp, veh, solvers, MEMORY.unpack(MEM), [M2[i] for i in range(3)], ops)
    f2 = ca.Function("allocation_stage2", [MEM, M2, TUNE, VEH], [ca.vertcat(*y2), ca.vertcat(*m2)],
                     ["memory", "moments", "tuning", "vehicle"], ["outputs", "memory_next"])
    return f1, f2, names


def _table(strat: Strategy, stage: int, flat: Sequence[Any]) -> tuple[list[list[Any]], int, list[tuple[int, int]]]:
    """:func:`~.ahp.schedule_table` of ``stage`` with its entries ``flat`` (from the memory)."""
    ng, blocks = ahp.schedule_shape(strat, stage)
    n = ng + blocks[-1][1]
    return [list(flat[k:k + n]) for k in range(0, len(flat), n)], ng, blocks


def _stage1(c: AllocationConfig, strat: Strategy, alpha_balance: Any, vp: VehicleParams, veh: list[Any],
            S1: GraphSolve, mem: dict[str, list[Any]], inp: dict[str, list[Any]], ops: Any
            ) -> tuple[list[Any], list[Any]]:
    ca = casadi_module()
    c1, c2 = c.stage1, c.stage2
    dt = inp["dt"][0]
    measured = inp["measured"]
    # the fan-model switch (hysteresis, and the engines' last miss)
    active, held = fan_switch(mem["fan_active"][0], mem["fan_held"][0], inp["fan_on"][0] > 0.5, measured[2],
                              mem["engines_short"][0] > 0.5, dt, c2.fan_on_threshold, c2.fan_off_threshold,
                              c2.fan_engage_hold, ops)
    active = ops.if_else(active, 1.0, 0.0)
    # the nozzles reach this cycle what stage 2's Eq. 19 windows about its last command allow
    prev2 = select(mem["s2_has"][0] > 0.5, mem["s2_cmd"], measured, ops)
    wins = effector_windows(vp, prev2, dt, active > 0.5, c2.fan_floor, ops)
    reach = ops.fmax(wins[3].hi, wins[4].hi)
    d = [finite_or(v, 0.0, ops) for v in inp["demand"]]
    st = [finite_or(v, 0.0, ops) for v in inp["state"]]
    st[0] = ops.fmax(st[0], 0.0)
    V, gamma = st[0], st[1]
    gk, ck = d[6], d[7]
    a_k = frames.matvec(frames.L_kg(gk, ck, ops), d[3:6])
    dp = [V, gk, ck, *a_k]
    memb = ahp.memberships_of(c.expert, V, gamma, dp[4], ops)
    w = ahp.schedule_weights(*_table(strat, 1, mem["table1"]), memb, [*mem["sc1_group"], *mem["sc1_sub"]],
                             c1.correction, ops)
    has1 = mem["s1_has"][0] > 0.5
    angles0 = select(has1, mem["s1_cmd"][:3], st[3:6], ops)
    shift = ops.and_(ops.and_(c1.pitch_referenced > 0.5, mem["gk_has"][0] > 0.5), has1)
    angles0[0] = ops.if_else(shift, angles0[0] + mem["gk"][0] - gk, angles0[0])
    aero = default_aero(vp)
    T0 = thrust_at_angles(dp, *angles0, vp, aero, ops)
    Tz_ref = ops.if_else(has1, mem["s1_cmd"][5], T0[2])
    ty_reach = vane_reach(vp, c1, Tz_ref, active > 0.5, ops)
    lbx, ubx = stage1_bounds(vp, c1, active > 0.5, gk, (angles0, dt), V, ty_reach, ops)
    abal = ops.if_else(alpha_balance < 0.5, -gk, 0.0)
    tail = [nozzle_tangent(c1, reach, ops), c1.w_slack, c1.yaw_balance, active, engines_thrust(vp, c1, ops),
            c2.fan_floor]
    p = ca.vertcat(*dp, *angles0, abal, *w, *tail, *veh)
    eq2 = eq2_function(default_aero)
    vehv = ca.vertcat(*veh)

    def start(x: Sequence[Any]) -> list[Any]:
        """As :meth:`Stage1Allocator.solve_raw` starts: six variables, and slacks at the Eq. 2
        residual there; a warm start (all of ``x``) keeps its slacks."""
        x = [finite_or(v, 0.0, ops) for v in x]
        x0 = into_cone(clip(x[:6], lbx[:6], ubx[:6], ops), vp, c1, c2.fan_floor, active > 0.5, reach, ops)
        if len(x) > 6:
            return [*x0, *(ops.fmax(v, 0.0) for v in x[6:])]
        r = eq2(ca.vertcat(*x0), ca.vertcat(*dp), vehv)
        return [*x0, *(ops.fmax(r[i], 0.0) for i in range(3)), *(ops.fmax(-r[i], 0.0) for i in range(3))]

    cold_x = start([*angles0, *T0])
    warm = mem["s1_warm"][0] > 0.5
    x0 = select(warm, start(predicted_start(mem["s1_x"], mem["s1_x_prev"], mem["s1_prev"][0] > 0.5, ops)),
                cold_x, ops)
    zero_x, zero_g = [0.0] * S1.nx, [0.0] * S1.ng
    lam_x0 = select(warm, mem["s1_lam_x"], zero_x, ops)
    lam_g0 = select(warm, mem["s1_lam_g"], zero_g, ops)
    LBX, UBX = ca.vertcat(*lbx), ca.vertcat(*ubx)
    solW = S1(ca.vertcat(*x0), p, LBX, UBX, ca.vertcat(*lam_x0), ca.vertcat(*lam_g0))
    eW = S1.exit(solW, lbx, ubx, ops)
    ok_warm = eW["success"]  # a warm start must converge: every point of the elastic problem is feasible
    # The elastic problem is feasible inside the window whatever the demand, so a failed
    # warm-started solve is retried cold from the previous command (no multipliers).  Without a
    # warm start the first solve was that one already.
    retry = ops.and_(ops.not_(ok_warm), warm)
    solC = when("stage1_retry", retry,
                 lambda x, pp, lo, hi: S1(x, pp, lo, hi),
                 [ca.vertcat(*cold_x), p, LBX, UBX], ca.vertcat(*solW))
    solC = ca.vertsplit(solC)
    eC = S1.exit(solC, lbx, ubx, ops)
    ok = ops.or_(ok_warm, eC["acceptable"])
    sol = select(ok_warm, solW, solC, ops)
    e = S1.exit(sol, lbx, ubx, ops)
    xs = list(e["x"][:6])
    xs[4] = ops.if_else(active > 0.5, xs[4], 0.0)  # the solver returns the fixed bound to round-off
    # last resort: hold the previous angles with the thrust that meets Eq. 2 there, clipped to the box
    a, b, m = angles0
    prev_T = select(has1, mem["s1_cmd"][3:6], [0.0, 0.0, 0.0], ops)
    T_ok = ops.fabs(T0[0] + T0[1] + T0[2]) < INF
    T = select(T_ok, T0, prev_T, ops)
    fb = into_cone(clip([a, b, m, *T], lbx[:6], ubx[:6], ops), vp, c1, c2.fan_floor, active > 0.5, reach, ops)
    x = select(ok, xs, fb, ops)
    names = STAGE1_X
    values = dict(zip(names, x, strict=True))
    ranges = [r for r in c1.ranges if r.name in values]
    flags = ahp.out_of_range_flags(ranges, values, ops)
    subs = [mem["sc1_sub"][3 * i:3 * i + 3] for i in range(3)]
    g_log, s_log, corrected = ahp.correction_update(mem["sc1_group"], subs, mem["sc1_on"][0] > 0.5, ranges, flags,
                                                    c.self_correction, dt, ops)
    r = eq2(ca.vertcat(*x), ca.vertcat(*dp), vehv)
    resid = largest([ops.fabs(r[i]) for i in range(3)], ops)
    resid = ops.if_else(ops.fabs(resid) < INF, resid, INF)
    exact = ops.and_(ops.and_(ok, e["success"]), resid <= EXACT_TOL)
    oor = [0.0] * 6
    for rg, f in zip(ranges, flags, strict=True):
        oor[names.index(rg.name)] = ops.if_else(f, 1.0, 0.0)
    bit = lambda v: ops.if_else(v, 1.0, 0.0)  # noqa: E731
    out = STAGE1_OUTPUTS.pack({
        "command": x, "weights": w, "memberships": memb, "out_of_range": oor, "fan_active": [active],
        "residual": [resid], "success": [bit(exact)], "status": [e["status"]], "iterations": [e["iterations"]],
        "fallback": [bit(ops.not_(ok))]})
    new = dict(mem)
    new.update({
        "s1_has": [1.0], "s1_cmd": x, "s1_warm": [bit(ok)],
        "s1_x_prev": select(ok, mem["s1_x"], zero_x, ops), "s1_prev": [bit(ops.and_(ok, warm))],
        "s1_x": select(ok, e["x"], zero_x, ops), "s1_lam_x": select(ok, e["lam_x"], zero_x, ops),
        "s1_lam_g": select(ok, e["lam_g"], zero_g, ops), "gk_has": [1.0], "gk": [gk],
        "sc1_group": g_log, "sc1_sub": [v for s in s_log for v in s], "sc1_on": [bit(corrected)],
        "fan_active": [active], "fan_held": [held],
        "forces": x[3:6], "memberships": memb, "V": [V], "measured": measured, "dt": [dt]})
    return out, MEMORY.pack(new)


def _search(S: GraphSolve, rescue: GraphSolve | None, nu: int, p: Any, lbx: list[Any], ubx: list[Any], prev_x: Any,
            warm: Any, wx: Any, wlx: Any, wlg: Any, guess: Any, name: str, ops: Any) -> list[Any]:
    """Stage 2's search over its starts and its rescue (see :meth:`Stage2Allocator._solve_with_restarts`),
    packed: ``(iterations, answer)``."""
    ca = casadi_module()
    n = S.pack_size
    LBX, UBX = ca.vertcat(*lbx), ca.vertcat(*ubx)

    def attempt(state: Any, x0: Any, lx: Any, lg: Any, pp: Any, lo: Any, hi: Any) -> list[Any]:
        # state = (done, have, iterations, best[n], last[n])
        st = ca.vertsplit(state)
        have, iters = st[1], st[2]
        best = st[3:3 + n]
        lo_l, hi_l = ca.vertsplit(lo), ca.vertsplit(hi)
        x0c = ca.vertcat(*clip([finite_or(x0[i], 0.0, ops) for i in range(S.nx)], lo_l, hi_l, ops))
        sol = S(x0c, pp, lo, hi, lx, lg)
        e = S.exit(sol, lo_l, hi_l, ops)
        iters = iters + ops.fmax(e["iterations"], 0.0)
        # a stall just off the box: once more from inside it, by the convexified rescue where it is one
        again = ops.and_(e["stall"], ops.not_(e["acceptable"]))
        inside = ca.vertcat(*clip(e["x"], lo_l, hi_l, ops))
        resolve = rescue if rescue is not None else S
        sol = ca.vertsplit(when(f"{name}_again", again, lambda xx, p2, a2, b2: resolve(xx, p2, a2, b2),
                                 [inside, pp, lo, hi], ca.vertcat(*sol)))
        e2 = S.exit(sol, lo_l, hi_l, ops)
        iters = iters + ops.if_else(again, ops.fmax(e2["iterations"], 0.0), 0.0)
        acc = e2["acceptable"]
        f_best = best[2 * S.nx + 2 * S.ng]
        better = ops.and_(acc, ops.or_(have < 0.5, e2["f"] < f_best))
        best = select(better, sol, best, ops)
        have = ops.or_(have > 0.5, acc)
        slack = ahp.ordered_sum(best[nu:S.nx])
        done = ops.and_(acc, slack <= SLACK_TOL)
        return [ops.if_else(done, 1.0, 0.0), ops.if_else(have, 1.0, 0.0), iters, *best, *sol]

    state: Any = ca.vertcat(0.0, 0.0, 0.0, ca.DM.zeros(2 * n))
    zeros_x, zeros_g = ca.DM.zeros(S.nx), ca.DM.zeros(S.ng)
    mid = [0.5 * (a + ops.if_else(ops.fabs(b) < INF, b, a)) for a, b in zip(lbx, ubx, strict=True)]
    starts = [(warm, wx, wlx, wlg), (True, guess, zeros_x, zeros_g), (True, prev_x, zeros_x, zeros_g),
              (True, ca.vertcat(*mid), zeros_x, zeros_g)]
    for k, (enabled, x0, lx, lg) in enumerate(starts):
        st = ca.vertsplit(state)
        done = st[0] > 0.5
        if k >= 2:
            # a warm-started inexact answer is checked against the component guess only
            # (saturation lasts for many cycles; one more solve each); a cold start tries every start
            done = ops.or_(done, ops.and_(st[1] > 0.5, warm))
        run = ops.and_(enabled, ops.not_(done))
        state = when(f"{name}_start{k}", run, attempt, [state, x0, lx, lg, p, LBX, UBX], state)
        if k >= 2:
            st = ca.vertsplit(state)
            state = ca.vertcat(ops.if_else(done, 1.0, st[0]), *st[1:])
    if rescue is not None:
        # last resort, from the component guess: with no acceptable answer, or a cold search that missed
        st = ca.vertsplit(state)
        need = ops.or_(st[1] < 0.5, ops.and_(ops.not_(warm), ahp.ordered_sum(st[3:3 + n][nu:S.nx]) > SLACK_TOL))

        def last_resort(state_: Any, x0: Any, pp: Any, lo: Any, hi: Any) -> list[Any]:
            st_ = ca.vertsplit(state_)
            have, iters, best = st_[1], st_[2], st_[3:3 + n]
            lo_l, hi_l = ca.vertsplit(lo), ca.vertsplit(hi)
            r = rescue(ca.vertcat(*clip(ca.vertsplit(x0), lo_l, hi_l, ops)), pp, lo, hi)
            e = rescue.exit(r, lo_l, hi_l, ops)
            take = ops.or_(have < 0.5, ops.and_(e["acceptable"], e["f"] < best[2 * S.nx + 2 * S.ng]))
            return [st_[0], 1.0, iters + ops.fmax(e["iterations"], 0.0), *select(take, r, best, ops), *st_[3 + n:]]

        state = when(f"{name}_rescue", need, last_resort, [state, guess, p, LBX, UBX], state)
    st = ca.vertsplit(state)
    have, iters = st[1], st[2]
    best, last = st[3:3 + n], st[3 + n:]
    return [iters, *select(have > 0.5, best, last, ops)]


def _stage2(c: AllocationConfig, strat: Strategy, vp: VehicleParams, veh: list[Any],
            solvers: dict[str, GraphSolve | None], mem: dict[str, list[Any]], moments: list[Any], ops: Any
            ) -> tuple[list[Any], list[Any]]:
    ca = casadi_module()
    c2 = c.stage2
    active = mem["fan_active"][0] > 0.5
    dt = mem["dt"][0]
    prev = select(mem["s2_has"][0] > 0.5, mem["s2_cmd"], mem["measured"], ops)
    wins = effector_windows(vp, prev, dt, active, c2.fan_floor, ops)
    aero = default_aero(vp)
    Vs = finite_or(mem["V"][0], 0.0, ops)
    k_l, k_m, k_n = aero.surface_gains(Vs)
    l_c, m_c, n_c = (finite_or(v, 0.0, ops) for v in moments)
    Txd, Tyd, Tzd = (finite_or(v, 0.0, ops) for v in mem["forces"])
    Tyd = ops.if_else(active, Tyd, 0.0)
    mr = moment_range(l_c, m_c, k_l, k_m, wins[6], wins[7], ops)
    w = ahp.schedule_weights(*_table(strat, 2, mem["table2"]), mem["memberships"],
                             [*mem["sc2_group"], *mem["sc2_sub"]],
                             c2.correction, ops)
    prices = [c2.w_slack, c2.w_slack * c2.moment_priority]
    p9 = [Txd, Tyd, Tzd, l_c, n_c, *mr]
    p = ca.vertcat(*p9, *w, *prices, pairing_weight(c2, prev, ops), *veh)

    def model(S: GraphSolve, rescue: GraphSolve | None, idx: tuple[int, ...], nslack: int, tag: str
              ) -> Callable[..., list[Any]]:
        def body(pp: Any, lo: Any, hi: Any, prev6: Any, wflag: Any, wx: Any, wlx: Any, wlg: Any, guess: Any
                 ) -> list[Any]:
            lbx, ubx, prv = ca.vertsplit(lo), ca.vertsplit(hi), ca.vertsplit(prev6)
            prev_x = ca.vertcat(*[prv[i] for i in idx], *([0.0] * nslack))
            found = _search(S, rescue, len(idx), pp, lbx, ubx, prev_x, wflag[0] > 0.5, wx, wlx, wlg, guess,
                            f"stage2_{tag}", ops)
            iters, sol = found[0], found[1:]
            e = S.exit(sol, lbx, ubx, ops)
            ok = ops.if_else(e["acceptable"], 1.0, 0.0)
            cand = list(prv)
            for j, i in enumerate(idx):
                cand[i] = ops.if_else(ok > 0.5, e["x"][j], prv[i])
            return [ok, iters, ops.if_else(e["success"], 1.0, 0.0), e["status"], *cand, *e["x"], *e["lam_x"],
                    *e["lam_g"]]
        return body

    S_on, S_off = solvers["on"], solvers["off"]
    assert S_on is not None and S_off is not None
    results = []
    for S, rescue, idx, nslack, tag, run in (
            (S_on, solvers["on_rescue"], _ON_IDX, STAGE2_NSLACK_ON, "on", active),
            (S_off, solvers["off_rescue"], _OFF_IDX, STAGE2_NSLACK_OFF, "off", ops.not_(active))):
        lbx = [wins[i].lo for i in idx] + [0.0] * nslack
        ubx = [wins[i].hi for i in idx] + [INF] * nslack
        guess = component_guess(vp, p9, tag == "on", nslack, ops)
        size = 10 + 2 * S.nx + S.ng
        # only the active model's search runs
        res = when(f"stage2_{tag}", run, model(S, rescue, idx, nslack, tag),
                    [p, lbx, ubx, prev[:6], mem[f"{tag}_warm"],
                     predicted_start(mem[f"{tag}_x"], mem[f"{tag}_x_prev"], mem[f"{tag}_prev"][0] > 0.5, ops),
                     mem[f"{tag}_lam_x"], mem[f"{tag}_lam_g"], guess], ca.DM.zeros(size))
        results.append(ca.vertsplit(res))
    R_on, R_off = results
    head = select(active, R_on[:10], R_off[:10], ops)
    have, iters, success, status = head[:4]
    cand = head[4:10]
    ok = have > 0.5
    # Eq. 19: final position/rate clamp of the engine and fan commands (an inactive fan's window is {0})
    cmd = [wins[i].clamp(cand[i], ops) for i in range(6)]
    Tx, Ty, Tz, l_T, m_T, n_T = effector_wrench(*cmd, vp.geometry, ops)
    # Eq. 20: residual moments to the surfaces, within their windows
    da, de = surface_handoff(l_c - l_T, m_c - m_T, k_l, k_m, wins[6], wins[7], c2.gain_eps, ops)
    cmd += [da, de]
    l_s, m_s, n_s = k_l * da, k_m * de, k_n * da
    achieved = [Tx, Ty, Tz, l_T + l_s, m_T + m_s, n_T + n_s]
    bit = lambda v: ops.if_else(v, 1.0, 0.0)  # noqa: E731

    def saturated(x: Any, wdw: Window) -> Any:
        return ops.and_(wdw.hi > wdw.lo, wdw.at_bound(x, SAT_TOL * (1.0 + ops.fabs(x)), ops))

    sat = [bit(saturated(cmd[i], wins[i])) for i in range(6)] + [
        bit(ops.fabs(l_c - l_T - l_s) > 1e-9 * (1.0 + ops.fabs(l_c))),
        bit(ops.fabs(m_c - m_T - m_s) > 1e-9 * (1.0 + ops.fabs(m_c)))]
    values = dict(zip(EFFECTOR_NAMES[:6], cmd[:6], strict=True))
    ranges = [r for r in c2.ranges if r.name in values]
    flags = ahp.out_of_range_flags(ranges, values, ops)
    g_log, s_log, corrected = ahp.correction_update(mem["sc2_group"], [mem["sc2_sub"][:3], mem["sc2_sub"][3:]],
                                                    mem["sc2_on"][0] > 0.5, ranges, flags, c.self_correction, dt, ops)
    oor = [0.0] * 6
    for rg, f in zip(ranges, flags, strict=True):
        oor[EFFECTOR_NAMES.index(rg.name)] = bit(f)
    demand = [Txd, Tyd, Tzd, l_c, m_c, n_c]
    miss = largest([ops.fabs(a - b) for a, b in zip(achieved, demand, strict=True)], ops)
    exact = ops.and_(ops.and_(ok, success > 0.5), miss <= EXACT_TOL)
    out = STAGE2_OUTPUTS.pack({
        "commands": cmd, "demand": demand, "achieved": achieved, "saturated": sat, "moment_range": list(mr),
        "weights": w, "out_of_range": oor, "fan_active": [bit(active)], "success": [bit(exact)],
        "status": [status], "iterations": [iters], "fallback": [bit(ops.not_(ok))]})
    new = dict(mem)
    no, nf = S_on, S_off
    on_x, on_lx, on_lg = R_on[10:10 + no.nx], R_on[10 + no.nx:10 + 2 * no.nx], R_on[10 + 2 * no.nx:]
    off_x, off_lx, off_lg = R_off[10:10 + nf.nx], R_off[10 + nf.nx:10 + 2 * nf.nx], R_off[10 + 2 * nf.nx:]
    keep_on = ops.not_(active)
    keep_off = active
    upd_on, upd_off = ops.and_(active, ok), ops.and_(ops.not_(active), ok)

    def warm(key: str, keep: Any, upd: Any, vals: Sequence[Sequence[Any]]) -> None:
        new[f"{key}_warm"] = [ops.if_else(keep, mem[f"{key}_warm"][0], bit(upd))]
        # the solution before the new one, where the two follow on (see predicted_start)
        new[f"{key}_x_prev"] = [ops.if_else(keep, o, ops.if_else(upd, x, 0.0))
                                for o, x in zip(mem[f"{key}_x_prev"], mem[f"{key}_x"], strict=True)]
        new[f"{key}_prev"] = [ops.if_else(keep, mem[f"{key}_prev"][0],
                                          bit(ops.and_(upd, mem[f"{key}_warm"][0] > 0.5)))]
        for part, v in zip(("x", "lam_x", "lam_g"), vals, strict=True):
            new[f"{key}_{part}"] = [ops.if_else(keep, o, ops.if_else(upd, x, 0.0))
                                    for o, x in zip(mem[f"{key}_{part}"], v, strict=True)]

    warm("on", keep_on, upd_on, (on_x, on_lx, on_lg))
    warm("off", keep_off, upd_off, (off_x, off_lx, off_lg))
    new.update({"s2_has": [1.0], "s2_cmd": cmd, "sc2_group": g_log, "sc2_sub": [v for s in s_log for v in s],
                "sc2_on": [bit(corrected)], "engines_short": [bit(ops.and_(ops.not_(active), miss > EXACT_TOL))]})
    return out, MEMORY.pack(new)


__all__ = ["MEMORY", "STAGE1_INPUTS", "STAGE1_OUTPUTS", "STAGE2_OUTPUTS", "STATUS", "cycle_functions",
           "graph_key"]


# --------------------------------------------------------------------------- compiled and run
def half_source(fn: Any, rescue: bool) -> str:
    """C of one half (:func:`cycle_functions`), its solvers patched to report their exits."""
    from ..codegen import generate_c
    from .backends.casadi_codegen import patched_solvers

    return patched_solvers(generate_c(fn), half_solvers(fn.name(), rescue))


def half_solvers(name: str, rescue: bool) -> list[NLPDefinition]:
    """The NLPs of the solves in the half ``name`` (stage 2: fan on and off, and their rescues)."""
    if name == "allocation_stage1":
        return [stage1_nlp(default_aero)]
    return [stage2_nlp_fan_on(), stage2_nlp_fan_off()] * (2 if rescue else 1)


def cycle_libraries(cfg: AllocationConfig, strategy: str | None = None, compile_into: Any = None) -> list[Any]:
    """Library files of the two halves (found, or compiled; :mod:`microraptor.codegen`).

    Named by the core's sources and the data the graphs are built from (:func:`graph_key`), so a
    library is found without building its graph; the graph and its C are made only to compile it.
    """
    from .. import codegen

    key = codegen.package_fingerprint() + repr(graph_key(cfg)) + " ".join(p.name for p in flat_table(cfg, strategy))
    rescue = cfg.stage2.rescue_backend == CONVEXIFIED
    out = []
    for k, name in enumerate(("allocation_stage1", "allocation_stage2")):
        lib = codegen.library_name(name, key + name)
        out.append(codegen.find_or_compile(lib, lambda k=k: half_source(cycle_functions(cfg, strategy)[k], rescue),
                                           compile_into, name))
    return out
