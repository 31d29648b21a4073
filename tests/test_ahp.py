"""SC-AHP (paper Section 4.2, Eq. 8-13): consistency, the paper's priorities, self-correction, blending."""

from __future__ import annotations

import math

import numpy as np
import pytest

from microraptor.allocation import ahp
from microraptor.allocation.config import TASKS, default_config
from microraptor.errors import ParameterError

EQ9 = [[1.0, 5.0, 2.5], [0.2, 1.0, 0.5], [0.4, 2.0, 1.0]]
A_PAPER = (62.50, 0.1250, 2.50e-5)  # Eq. 10-11 (docs/readings.md)
W_PAPER = (20.83, 0.04167, 8.33e-6)  # Eq. 13 with equal subordinate priorities
REL_PRINTED = 5e-4  # the paper's numbers carry 4 significant digits
CONSISTENT = 1e-12
CFG = default_config()


def test_eq9_is_consistent() -> None:
    a = np.array(EQ9)
    assert ahp.consistency_ratio(a) < CONSISTENT
    for i in range(3):
        for j in range(3):
            for k in range(3):
                assert a[i, j] == pytest.approx(a[i, k] / a[j, k], rel=1e-12)  # Eq. 8


def test_eq10_11_group_priorities() -> None:
    A = ahp.group_priorities(EQ9, CFG.stage1.correction)
    assert A == pytest.approx(A_PAPER, rel=REL_PRINTED)


def test_eq13_weights_of_strategy1() -> None:
    t = CFG.strategy("strategy1").task("cruise")
    w = ahp.hierarchy_weights(t.group, [t.S1, t.S2, t.S3], CFG.stage1.correction)
    for k in range(3):
        assert w[3 * k:3 * k + 3] == pytest.approx([W_PAPER[k]] * 3, rel=REL_PRINTED)


def test_strategy2_weight_ratios() -> None:
    t = CFG.strategy("strategy2").task("cruise")
    w = ahp.hierarchy_weights(t.group, [t.S1, t.S2, t.S3], CFG.stage1.correction)
    assert w[3] / w[6] == pytest.approx(100.0, rel=1e-9)  # w_alpha2 / w_Tx (docs/readings.md)
    assert w[8] / w[6] == pytest.approx(2.0, rel=1e-9)  # w_Tz = 2 w_Tx


def test_stage2_weight_ratio() -> None:
    t = CFG.strategy("strategy1").task("cruise")
    w = ahp.hierarchy_weights(t.stage2_group, [t.thrusts, t.deflections], CFG.stage2.correction)
    assert w[:3] / w[3] == pytest.approx([1e-2, 1e-2, 1.5e-2], rel=1e-9)  # docs/readings.md


@pytest.mark.parametrize("strategy", ["strategy1", "strategy2"])
def test_the_lateral_manoeuvre_prices_beta_and_mu_a_third_of_alpha(strategy: str) -> None:
    """data/allocation.toml: in the lateral manoeuvre bank and sideslip are penalised 3x less than
    alpha (S2 priorities 3 : 1 : 1); the other tasks keep the strategy's default judgements."""
    s = CFG.strategy(strategy)
    lat = s.task("lateral_manoeuvre")
    w = ahp.hierarchy_weights(lat.group, [lat.S1, lat.S2, lat.S3], CFG.stage1.correction)
    assert w[3:6] / w[3] == pytest.approx([1.0, 1 / 3, 1 / 3], rel=1e-12)
    cruise = s.task("cruise")
    for task in TASKS:
        if task != "lateral_manoeuvre":
            t = s.task(task)
            assert np.array_equal(t.S2, cruise.S2) and np.array_equal(t.group, cruise.group), task


def test_inconsistent_matrix_has_positive_cr() -> None:
    bad = [[1.0, 9.0, 1 / 9], [1 / 9, 1.0, 9.0], [9.0, 1 / 9, 1.0]]
    assert ahp.consistency_ratio(bad) > 0.1


def _sc() -> ahp.SelfCorrectingAHP:
    c = CFG.stage1
    return ahp.SelfCorrectingAHP(c.correction, (3, 3, 3), c.ranges, CFG.self_correction)


def test_self_correction_raises_and_relaxes() -> None:
    t = CFG.strategy("strategy1").task("cruise")
    mats = (t.group, [t.S1, t.S2, t.S3])
    sc = _sc()
    w0 = sc.weights(*mats)
    bad = sc.update({"alpha": 0.0, "beta": math.radians(45.0), "mu": 0.0, "Ty": 0.0}, 0.01)
    assert bad == ["beta"]
    w1 = sc.weights(*mats)
    # beta's weight within S2 and S2 against the other groups both rise
    assert w1[4] / w1[3] == pytest.approx(CFG.self_correction.factor * w0[4] / w0[3], rel=1e-12)
    assert w1[4] / w1[1] > w0[4] / w0[1]
    g, subs = sc.matrices(*mats)
    for m in [g, *subs]:
        assert ahp.consistency_ratio(m) < CONSISTENT
    # relax: after 20 time constants with everything in range, back to nominal
    tau = CFG.self_correction.tau
    for _ in range(200):
        sc.update({"alpha": 0.0, "beta": 0.0, "mu": 0.0, "Ty": 0.0}, 0.1 * tau)
    assert sc.weights(*mats) == pytest.approx(w0, rel=1e-8)
    assert not sc.corrected


def test_self_correction_is_capped() -> None:
    t = CFG.strategy("strategy1").task("cruise")
    mats = (t.group, [t.S1, t.S2, t.S3])
    sc = _sc()
    w0 = sc.weights(*mats)
    for _ in range(100):
        sc.update({"Ty": 50.0}, 0.01)
    w = sc.weights(*mats)
    ratio = (w[7] / w[6]) / (w0[7] / w0[6])
    assert ratio == pytest.approx(CFG.self_correction.cap, rel=1e-12)


def test_blend_keeps_consistency() -> None:
    s = CFG.strategy("strategy1")
    for V, gamma, a_lat in ((0.0, 0.0, 0.0), (3.0, 0.5, 0.0), (12.0, 0.0, 2.0), (30.0, 0.0, 5.0)):
        mem = ahp.task_memberships(CFG.expert, V, gamma, a_lat)
        assert mem.sum() == pytest.approx(1.0, abs=1e-12) and np.all(mem >= 0)
        g, subs = ahp.scheduled_matrices(s, mem, 1)
        for m in [g, *subs]:
            assert ahp.consistency_ratio(m) < 1e-9
            assert np.allclose(m * m.T, 1.0)


@pytest.mark.parametrize(
    ("V", "gamma_deg", "a_lat", "task"),
    [(0.5, 0.0, 0.0, "hover"), (1.0, 63.0, 0.0, "vertical_takeoff"), (10.0, 0.0, 0.0, "transition"),
     (30.0, 0.0, 0.0, "cruise"), (10.0, 0.0, 5.0, "lateral_manoeuvre")],
)
def test_expert_rule_picks_task(V: float, gamma_deg: float, a_lat: float, task: str) -> None:
    mem = ahp.task_memberships(CFG.expert, V, math.radians(gamma_deg), a_lat)
    assert mem[TASKS.index(task)] == pytest.approx(1.0)


def test_lateral_manoeuvre_relaxes_bank_weight() -> None:
    s = CFG.strategy("strategy1")
    w_lat = ahp.hierarchy_weights(*ahp.scheduled_matrices(s, np.eye(5)[4], 1), CFG.stage1.correction)
    w_cru = ahp.hierarchy_weights(*ahp.scheduled_matrices(s, np.eye(5)[3], 1), CFG.stage1.correction)
    assert w_lat[5] < w_cru[5]


def test_config_rejects_non_reciprocal() -> None:
    from microraptor.allocation.config import _matrix

    with pytest.raises(ParameterError):
        _matrix([[1.0, 2.0, 1.0], [2.0, 1.0, 1.0], [1.0, 1.0, 1.0]], "m", 3)
    with pytest.raises(ParameterError):
        ahp.SelfCorrectingAHP((1.0,), (3, 3), CFG.stage1.ranges, CFG.self_correction)
    with pytest.raises(ParameterError):
        CFG.strategy("no_such_strategy")


@pytest.mark.parametrize("stage", [1, 2])
@pytest.mark.parametrize("strategy", ["strategy1", "strategy2"])
def test_fast_schedule_matches_matrix_path(stage: int, strategy: str) -> None:
    s = CFG.strategy(strategy)
    c = CFG.stage1 if stage == 1 else CFG.stage2
    sizes = (3, 3, 3) if stage == 1 else (3, 3)
    sc = ahp.SelfCorrectingAHP(c.correction, sizes, c.ranges, CFG.self_correction)
    fast = ahp.TaskSchedule(s, stage)
    rng = np.random.default_rng(3)
    for k in range(20):
        mem = rng.dirichlet(np.ones(5))
        if k % 3 == 0:
            sc.update({r.name: r.hi + 1.0 for r in c.ranges[:2]}, 0.01)
        want = sc.weights(*ahp.scheduled_matrices(s, mem, stage))
        assert fast.weights(mem, sc) == pytest.approx(want, rel=1e-12)


def _principal(m: object) -> np.ndarray:
    """The principal right eigenvector of a positive matrix, summing to 1 (Perron-Frobenius), by numpy."""
    vals, vecs = np.linalg.eig(np.asarray(m, dtype=float))
    v = np.real(vecs[:, int(np.argmax(np.real(vals)))])
    return v / v.sum()


@pytest.mark.parametrize("strategy", ["strategy1", "strategy2"])
@pytest.mark.parametrize("task", TASKS)
def test_hierarchy_weights_are_eq10_to_13_computed_independently(strategy: str, task: str) -> None:
    """Eq. 10-13 by numpy's eigen-decomposition: a group's priority (Eq. 10) times its correction factor
    (Eq. 11), times each member's priority within the group (Eq. 12-13); for both stages."""
    t = CFG.strategy(strategy).task(task)
    for group, members, correction in ((t.group, (t.S1, t.S2, t.S3), CFG.stage1.correction),
                                       (t.stage2_group, (t.thrusts, t.deflections), CFG.stage2.correction)):
        A = _principal(group) * np.array(correction)
        expected = np.concatenate([A[i] * _principal(m) for i, m in enumerate(members)])
        got = ahp.hierarchy_weights(group, list(members), correction)
        np.testing.assert_allclose(got, expected, rtol=1e-10)


SAATY_RI = {3: 0.58, 4: 0.90, 5: 1.12, 6: 1.24, 7: 1.32, 8: 1.41, 9: 1.45}  # Saaty (1980), Table 1.7


@pytest.mark.parametrize("n", sorted(SAATY_RI))
def test_consistency_ratio_is_saatys_for_a_perturbed_matrix(n: int) -> None:
    """CR = (lambda_max - n) / (n - 1) / RI(n), lambda_max from numpy, RI from Saaty's table."""
    rng = np.random.default_rng(n)
    w = rng.uniform(0.5, 3.0, n)
    a = w[:, None] / w[None, :]
    a[0, 1] *= 2.0
    a[1, 0] /= 2.0  # still reciprocal, no longer consistent
    lam = max(np.real(np.linalg.eigvals(a)))
    assert ahp.consistency_ratio(a) == pytest.approx((lam - n) / (n - 1) / SAATY_RI[n], rel=1e-12)
    assert ahp.consistency_ratio(w[:, None] / w[None, :]) < CONSISTENT


def test_a_pair_is_always_consistent() -> None:
    assert ahp.consistency_ratio([[1.0, 7.0], [1 / 7, 1.0]]) == 0.0


@pytest.mark.parametrize("bad", [[[1.0, 0.0], [1.0, 1.0]], [[1.0, -2.0], [-0.5, 1.0]], [[1.0, math.nan], [1.0, 1.0]],
                                 [[1.0, 2.0, 3.0]], [[1.0, 2.0], [0.5, 1.0], [2.0, 4.0]], [1.0, 2.0],
                                 [[1.0, math.inf], [0.0, 1.0]]])
def test_a_judgement_matrix_must_be_square_positive_and_finite(bad: object) -> None:
    with pytest.raises(ParameterError, match="square with positive finite entries"):
        ahp.priority_vector(bad)  # type: ignore[arg-type]


def test_priorities_are_normalised_row_geometric_means_for_an_inconsistent_matrix() -> None:
    """Eq. 12 on a matrix where the geometric means and the eigenvector differ: the geometric means."""
    a = [[1.0, 3.0, 0.5], [1 / 3, 1.0, 4.0], [2.0, 0.25, 1.0]]
    g = [(1.0 * 3.0 * 0.5) ** (1 / 3), (1 / 3 * 1.0 * 4.0) ** (1 / 3), (2.0 * 0.25 * 1.0) ** (1 / 3)]
    assert ahp.priority_vector(a) == pytest.approx([x / sum(g) for x in g], rel=1e-12)
    assert ahp.group_priorities(a, (2.0, 1.0, 0.5)) == pytest.approx(
        [2.0 * g[0] / sum(g), g[1] / sum(g), 0.5 * g[2] / sum(g)], rel=1e-12)
    with pytest.raises(ParameterError):
        ahp.group_priorities(a, (1.0, 1.0))
    with pytest.raises(ParameterError):
        ahp.hierarchy_weights(a, [a, a], (1.0, 1.0, 1.0))


def test_blending_is_the_weighted_geometric_mean() -> None:
    a, b = np.array([[1.0, 4.0], [0.25, 1.0]]), np.array([[1.0, 0.5], [2.0, 1.0]])
    got = ahp.blend_matrices([a, b], [3.0, 1.0])  # memberships normalised: 3/4 and 1/4
    assert got == pytest.approx(a ** 0.75 * b ** 0.25, rel=1e-12)
    for bad in ([0.0, 0.0], [1.0, -0.5]):
        with pytest.raises(ParameterError):
            ahp.blend_matrices([a, b], bad)


@pytest.mark.parametrize(("V", "gamma_deg", "a_lat"), [(0.0, 0.0, 0.0), (2.0, 40.0, 0.0), (6.0, 10.0, 1.0),
                                                      (14.0, -5.0, 0.0), (22.0, 0.0, 3.0), (40.0, 0.0, 9.0)])
def test_task_memberships_follow_the_ramps(V: float, gamma_deg: float, a_lat: float) -> None:
    """The expert rule written out: slow/fast ramps in V, climb ramp in gamma, lateral ramp in |a_lat|."""
    ex = CFG.expert

    def ramp(x: float, lo: float, hi: float) -> float:
        return 0.0 if x <= lo else 1.0 if x >= hi else (x - lo) / (hi - lo)

    gamma = math.radians(gamma_deg)
    lat, slow, fast = ramp(abs(a_lat), *ex.a_lateral), 1.0 - ramp(V, *ex.V_hover), ramp(V, *ex.V_cruise)
    climb = ramp(gamma, *ex.gamma_climb)
    lon = np.array([slow * climb, slow * (1 - climb), max(0.0, 1 - slow - fast), fast, 0.0]) * (1 - lat)
    lon[4] += lat
    assert ahp.task_memberships(ex, V, gamma, a_lat) == pytest.approx(lon / lon.sum(), abs=1e-12)


# ----------------------------------------------------------------- self-correction, written out
def _cruise_mats() -> tuple:
    t = CFG.strategy("strategy1").task("cruise")
    return t.group, [t.S1, t.S2, t.S3]


def _group_sums(w: np.ndarray) -> np.ndarray:
    return np.array([w[0:3].sum(), w[3:6].sum(), w[6:9].sum()])


def test_a_correction_raises_the_group_priority_by_the_factor() -> None:
    """Eq. 11 after one correction of beta (group S2): S2 against S1 and S3 rises by ``factor``, S1
    against S3 stays."""
    sc, mats = _sc(), _cruise_mats()
    g0 = _group_sums(sc.weights(*mats))
    sc.update({"beta": math.radians(45.0)}, 0.01)
    g1 = _group_sums(sc.weights(*mats))
    f = CFG.self_correction.factor
    assert (g1[1] / g1[0]) / (g0[1] / g0[0]) == pytest.approx(f, rel=1e-12)
    assert (g1[1] / g1[2]) / (g0[1] / g0[2]) == pytest.approx(f, rel=1e-12)
    assert (g1[0] / g1[2]) / (g0[0] / g0[2]) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("dt_over_tau", [0.1, 0.5, 1.0])
def test_a_correction_relaxes_exponentially_with_tau(dt_over_tau: float) -> None:
    """While everything is in range the log-multiplier decays as exp(-dt / tau): after dt the ratio
    beta/alpha within S2 is ``factor ** exp(-dt / tau)`` of the nominal; a negative dt relaxes nothing."""
    sc, mats = _sc(), _cruise_mats()
    w0 = sc.weights(*mats)
    sc.update({"beta": math.radians(45.0)}, 0.01)
    sc.update({"beta": 0.0}, -1.0)
    f = CFG.self_correction.factor
    assert (sc.weights(*mats)[4] / sc.weights(*mats)[3]) / (w0[4] / w0[3]) == pytest.approx(f, rel=1e-12)
    tau = CFG.self_correction.tau
    sc.update({"beta": 0.0}, dt_over_tau * tau)
    w = sc.weights(*mats)
    assert (w[4] / w[3]) / (w0[4] / w0[3]) == pytest.approx(f ** math.exp(-dt_over_tau), rel=1e-12)
    assert sc.corrected


def test_the_correction_resets_once_below_the_relax_floor() -> None:
    """The correction is dropped (``corrected`` false) exactly when every log-multiplier has relaxed
    below RELAX_FLOOR, and kept while any is above it."""
    sc = _sc()
    sc.update({"beta": math.radians(45.0)}, 0.01)
    step = math.log(CFG.self_correction.factor)
    tau = CFG.self_correction.tau
    above = tau * math.log(step / (4.0 * ahp.RELAX_FLOOR))  # leaves 4 floors of log
    sc.update({"beta": 0.0}, above)
    assert sc.corrected
    assert max(abs(sc.group_log).max(), *(abs(s).max() for s in sc.sub_log)) > ahp.RELAX_FLOOR
    sc.update({"beta": 0.0}, tau * math.log(8.0))  # now half a floor
    assert not sc.corrected
    assert not np.any(sc.group_log) and not any(np.any(s) for s in sc.sub_log)


def test_out_of_range_includes_both_range_ends_and_sees_both_sides() -> None:
    (r, *_) = CFG.stage1.ranges
    sc = _sc()
    assert sc.out_of_range({r.name: r.lo}) == [] and sc.out_of_range({r.name: r.hi}) == []
    assert sc.out_of_range({r.name: r.lo - 1e-9}) == [r.name]
    assert sc.out_of_range({r.name: r.hi + 1e-9}) == [r.name]
    assert sc.out_of_range({"not_a_range": 1e9}) == []


@pytest.mark.parametrize(("group", "index"), [(3, 0), (4, 0), (-1, 0), (0, 3), (0, 4), (0, -1)])
def test_a_range_outside_the_hierarchy_is_refused(group: int, index: int) -> None:
    from microraptor.allocation.config import VariableRange

    bad = VariableRange("x", -1.0, 1.0, group, index)
    with pytest.raises(ParameterError, match="'x': group/index outside the hierarchy"):
        ahp.SelfCorrectingAHP(CFG.stage1.correction, (3, 3, 3), (bad,), CFG.self_correction)


@pytest.mark.parametrize("n_correction", [2, 4])
def test_one_correction_factor_per_group(n_correction: int) -> None:
    with pytest.raises(ParameterError, match="one correction factor per group"):
        ahp.SelfCorrectingAHP((1.0,) * n_correction, (3, 3, 3), (), CFG.self_correction)
    with pytest.raises(ParameterError, match="one correction factor per group"):
        ahp.group_priorities(EQ9, (1.0,) * n_correction)


def test_one_subordinate_matrix_per_group() -> None:
    with pytest.raises(ParameterError, match="one subordinate matrix per group"):
        ahp.hierarchy_weights(EQ9, [EQ9] * 4, (1.0, 1.0, 1.0))


def test_matrix_checks_are_about_shape_and_sign() -> None:
    """A cube is not a matrix; a large square matrix is; priorities must be positive and finite."""
    with pytest.raises(ParameterError):
        ahp.priority_vector(np.ones((2, 2, 2)))
    assert ahp.priority_vector(np.ones((300, 300))) == pytest.approx(np.full(300, 1 / 300), rel=1e-12)
    for bad in ([1.0, 0.0], [1.0, -1.0], [1.0, math.inf], [1.0, math.nan]):
        with pytest.raises(ParameterError, match="positive and finite"):
            ahp.consistent_matrix(bad)
    assert ahp.consistency_ratio([[1.0]]) == 0.0


def test_the_consistency_ratio_of_a_consistent_matrix_is_never_negative() -> None:
    """lambda_max >= n for a positive reciprocal matrix (Perron-Frobenius); round-off below n is 0."""
    rng = np.random.default_rng(11)
    for _ in range(50):
        w = rng.uniform(0.01, 100.0, 5)
        assert ahp.consistency_ratio(w[:, None] / w[None, :]) >= 0.0


def test_memberships_are_normalised_when_the_speed_ramps_overlap() -> None:
    """Rules whose hover and cruise ramps overlap make slow + fast exceed 1: no negative membership,
    and the memberships still sum to 1."""
    from microraptor.allocation.config import ExpertRules

    rules = ExpertRules(V_hover=(10.0, 20.0), V_cruise=(0.0, 10.0), gamma_climb=(0.1, 0.2), a_lateral=(1.0, 2.0))
    mem = ahp.task_memberships(rules, 5.0, 0.0, 0.0)  # slow = 1, fast = 0.5
    assert mem.sum() == pytest.approx(1.0, abs=1e-12) and np.all(mem >= 0.0)
    assert mem[TASKS.index("cruise")] == pytest.approx(0.5 / 1.5, rel=1e-12)


def test_a_step_ramp_is_zero_at_its_edge() -> None:
    """A ramp with lo == hi is a step: 0 at the edge, 1 above."""
    from microraptor.allocation.config import ExpertRules

    rules = ExpertRules(V_hover=(2.0, 5.0), V_cruise=(8.0, 16.0), gamma_climb=(0.1, 0.2), a_lateral=(1.0, 1.0))
    assert ahp.task_memberships(rules, 12.0, 0.0, 1.0)[TASKS.index("lateral_manoeuvre")] == 0.0
    assert ahp.task_memberships(rules, 12.0, 0.0, 1.0 + 1e-12)[TASKS.index("lateral_manoeuvre")] == 1.0


@pytest.mark.parametrize("stage", [1, 2])
def test_the_fast_schedule_is_right_through_its_cache(stage: int) -> None:
    """The fast path remembers the last uncorrected weights: repeated, alternating, corrected and
    relaxed-back memberships all match the matrix path; unnormalised memberships are normalised."""
    s = CFG.strategy("strategy2")
    c = CFG.stage1 if stage == 1 else CFG.stage2
    sc = ahp.SelfCorrectingAHP(c.correction, (3, 3, 3) if stage == 1 else (3, 3), c.ranges, CFG.self_correction)
    fast = ahp.TaskSchedule(s, stage)
    a, b = (0.5, 0.2, 0.1, 0.1, 0.1), (0.0, 0.1, 0.3, 0.4, 0.2)

    def check(mem: tuple) -> None:
        want = sc.weights(*ahp.scheduled_matrices(s, mem, stage))
        got = fast.weights(mem, sc)
        assert isinstance(got, np.ndarray) and got == pytest.approx(want, rel=1e-12)

    for mem in (a, a, b, a, b, b):
        check(mem)
    sc.update({c.ranges[0].name: c.ranges[0].hi + 1.0}, 0.01)
    check(b)
    check(b)
    for _ in range(400):
        sc.update({}, CFG.self_correction.tau)
    assert not sc.corrected
    check(b)
    check(tuple(3.0 * m for m in a))
